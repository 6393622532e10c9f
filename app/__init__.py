"""Self-supervised visual grasping for a UR5e + RG6: twin, real cell, learning, operator UI."""

__version__ = "0.1.0"

"""Control, by concept (only the device contracts below it):

- :mod:`app.control.motion`: the one safety filter (``SafeArm``), jerk-limited Cartesian moves and
  streams, loop timing. Every other package moves the arm through it.
- :mod:`app.control.collection`: trajectory families, labels, capture, the collection loop.
- :mod:`app.control.grasping`: the coarse-to-fine controller, stage models, checks, fusion, verifiers.
- :mod:`app.control.trials`: the trial runner and its crash-safe log.
- :mod:`app.control.p0`: P0, the taught pre-grasp pose, and its geometry (its files: app.workflows).

Between the packages only what a package exports is imported (``tests/test_architecture.py``).
"""

"""Protocol emulators for the real cell's devices, each run as its own process on a loopback address.

- UR controller (``ur_main``): RTDE 30004, dashboard 29999, script port 30003, so the unmodified
  ``ur_rtde`` client (and ``app.hw.ur5e``) runs against it. ``ur_launch.UREmulatorProcess`` starts one
  and drives its fault switches.
- OnRobot RG6 on a Compute Box (``rg6_main``): Modbus TCP.

Nothing here is imported by the product at run time; only tests, benchmarks and ``python -m app emulate``.
"""

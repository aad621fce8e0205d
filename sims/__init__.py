"""Executors: the planar (point-robot) executor, the Drake Franka simulation with a
Cartesian impedance controller, and meshcat replay."""

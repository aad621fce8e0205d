"""Robot and world models: the Franka Panda (Pinocchio, example-robot-data), symbolic FK
for CasADi, IK, FCL collision worlds (point robots and the Franka), the bundled task
scenes and their demonstration generators.

Submodules are imported explicitly (``from models.point_world import PointWorld``) so that
importing ``models`` stays cheap.
"""

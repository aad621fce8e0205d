"""Trajectory optimisation with CasADi: the ``optimise`` generator (DESIGN.md)."""

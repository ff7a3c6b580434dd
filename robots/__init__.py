"""Robots as mathematics only: task samplers, dynamics, constraints, costs, features, simulated humans.

Nothing here knows about planners, renderers or files; ``vadcli.registry`` names each robot's parts.
"""

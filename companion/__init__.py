"""Companion-computer controller for an aerial mobile manipulator.

The pure core (frames, kinematics, control, trajectories) never touches a
socket, a clock or a global; I/O and time live in the modules at the edges.
"""

__version__ = "0.1.0"

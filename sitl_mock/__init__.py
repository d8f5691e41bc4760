"""sitl_mock: a pure-Python MAVLink mock autopilot (ArduPilot Copter / PX4) with inner-loop dynamics.

Three layers, each usable alone: :mod:`sitl_mock.dynamics` (pure physics and
inner loops), :mod:`sitl_mock.autopilot` (modes, commands, telemetry; no I/O)
and the byte/endpoint layer (:class:`MockVehicle` sans-I/O, :class:`MockServer`
on sockets/serial, :class:`Lockstep` in-process harness). See docs/mock.md.
"""

from sitl_mock.config import MockConfig, load_config, with_changes
from sitl_mock.harness import GroundStation, Lockstep
from sitl_mock.server import MockServer
from sitl_mock.vehicle import MockVehicle

__all__ = ["MockConfig", "load_config", "with_changes", "MockVehicle", "MockServer",
           "Lockstep", "GroundStation"]

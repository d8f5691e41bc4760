"""A pure-Python MAVLink mock autopilot with inner-loop vehicle dynamics."""

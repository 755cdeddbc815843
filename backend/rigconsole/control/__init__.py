"""The servo loop: command -> limits -> collision guard -> setpoint, at a fixed rate."""

"""The vehicle agent: fabric commands in, MAVLink to the autopilot out (core, shell, CLI)."""

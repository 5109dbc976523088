"""Fleets of real ArduPilot SITL copters (or `uav sim`) with their vehicle agents."""

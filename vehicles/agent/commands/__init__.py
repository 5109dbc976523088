"""The built-in command library: flight, motion, payload, mission and query commands."""

"""Real-autopilot test tier: PX4 SIH and ArduCopter SITL, each inside a network namespace."""

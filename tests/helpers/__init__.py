"""Helpers shared by the tests: simulated clients, a fake ArduCopter SITL, flight and planner helpers."""

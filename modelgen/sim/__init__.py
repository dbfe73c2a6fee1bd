"""Simulation: the tests' demands, the Python reference closed loop and the C closed loop."""

"""g1stack.sim: the simulated G1, built with MjSpec from the official MJCF."""

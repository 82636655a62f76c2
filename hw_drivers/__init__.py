"""g1stack.hw_drivers: the hardware abstraction layer, its backends and a simulated device for each."""

"""Backends, one module each, imported lazily through ``g1stack.hw_drivers.registry``."""

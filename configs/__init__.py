"""The presets shipped with g1stack, as package data: read them through g1stack.presets (by name or path)."""

"""Byte-exact encoders/decoders of the bus protocols, pure functions with no I/O (numpy + stdlib)."""

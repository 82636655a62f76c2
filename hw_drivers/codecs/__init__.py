"""Byte-exact encoders/decoders of the bus protocols, pure functions with no I/O (numpy + stdlib).

Modules, one protocol concept each (import the one you need; nothing is imported here):

- ``crc``              CRC-32 of the Unitree SDK (LowCmd_/LowState_) and CRC-16/KERMIT (GO-M8010-6)
- ``frames``           shared results and errors: ``Encoded`` (frame + clamp report), ``FrameError``, ``NonFiniteInput``
- ``unitree_hg``       LowCmd_/LowState_ of the G1 DDS interface, preallocated numpy codecs
- ``wireless_remote``  the 40-byte remote-control payload inside LowState_
- ``gom8010``          Unitree GO-M8010-6 RS-485 command/reply frames
- ``mit_can``          MIT mini-cheetah CAN frames and the motor range tables (CubeMars AK, Damiao DM)
- ``dynamixel``        Dynamixel Protocol 2.0 packets, device side (the backend itself uses the unmodified SDK)
- ``bench``            ``python -m g1stack.hw_drivers.codecs.bench``: timings against the 2 ms period

Frame layouts, scalings and sources for people wiring their own robot: docs/protocols.md.
"""

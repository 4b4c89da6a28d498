"""Hardware: the physical pendulum rig.

- ``hardware.protocol``: the serial protocol's framing (COBS, CRC-16/CCITT-FALSE) and messages
  (docs/hardware-protocol.md);
- ``hardware/firmware/``: the reference device side in C, unit-tested with gcc on the same
  vectors (``hardware/test_vectors.txt``).

The host driver, the emulator and the rig as a landscape are still to come (the hardware
issue).
"""

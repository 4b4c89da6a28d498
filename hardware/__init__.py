"""Hardware: the physical pendulum rig (docs/hardware.md).

- ``hardware.protocol``: the serial protocol's framing (COBS, CRC-16/CCITT-FALSE) and messages
  (docs/hardware-protocol.md);
- ``hardware/firmware/``: the reference device side in C, unit-tested with gcc on the same
  vectors (``hardware/test_vectors.txt``); ``hardware.device``: the same device logic in Python;
- ``hardware.emulator``: an emulated rig on a pseudo-terminal, faults included;
  ``hardware.firmware_emulator``: the reference firmware itself behind one (its main loop built
  for this computer with ``firmware/host_hal.c``);
- ``hardware.driver``: the host's driver, ``Rig`` (safety, reconnection), built of
  ``hardware.link`` (the serial port, its reader thread, requests), ``hardware.control`` (the
  fixed-rate episode and the reset), ``hardware.journal`` and ``hardware.errors``; its public
  names are all importable from ``hardware.driver``;
- ``hardware.check``: ``sigmascope hardware check``;
- ``hardware.rig``: the rig as a landscape (the MuJoCo pendulum's task, one real episode per
  evaluation); ``hardware.train``: ask/tell checkpointed after every episode
  (``sigmascope hardware train``).

The firmware's sources and the test vectors install with the package: ``FIRMWARE`` and
``TEST_VECTORS`` say where.
"""

from pathlib import Path

FIRMWARE = Path(__file__).resolve().parent / "firmware"  # the reference firmware's C sources
TEST_VECTORS = Path(__file__).resolve().parent / "test_vectors.txt"  # shared by C and Python

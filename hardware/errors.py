"""What the host's driver raises: everything a user must act on is a ``RigError``.

``hardware.driver`` re-exports these, so ``from sigmascope.hardware.driver import RigError``
keeps working.
"""

from __future__ import annotations

from sigmascope.hardware import protocol as p

LATCHED_REASON = 6  # NACK: the watchdog (or a fault) latched


class RigError(RuntimeError):
    """Something a user must act on: no device, a lost link, a refused command, a reboot."""


class LinkLost(RigError):
    """The serial link failed, or went silent while answers were due."""


class Refused(RigError):
    """The device answered NACK; ``reason`` is its code (protocol.NACK_REASONS)."""

    def __init__(self, kind: str, reason: int):
        self.kind, self.reason = kind, reason
        super().__init__(f"the rig refused {kind}: {p.NACK_REASONS.get(reason, str(reason))}")


class RigRebooted(RigError):
    """The device answered HELLO with a new boot id: it rebooted, and its encoder zero is lost."""

"""The error of every registry (landscapes, optimizers, recipes): a name that is not registered.
Below every layer, so that each registry raises the same error and the command line turns it
into one line and exit 2."""

from __future__ import annotations


class UnknownNameError(KeyError):
    """A name that is not registered; the message lists the valid ones."""

    def __init__(self, kind: str, name: str, valid: list[str]):
        self.kind, self.name, self.valid = kind, name, valid
        super().__init__(f"unknown {kind} {name!r}; valid: {', '.join(valid)}")

    def __str__(self) -> str:  # KeyError would quote the whole message
        return self.args[0]

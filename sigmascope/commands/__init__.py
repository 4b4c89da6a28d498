"""The ``sigmascope`` subcommands, one module each. A command module has ``NAME``, ``HELP``,
``add_arguments(parser)``, ``extras(args)`` (the optional parts of sigmascope its flags need,
checked before any work) and ``run(args) -> exit code``. Adding a command is one module and one
entry in ``COMMANDS``; ``sigmascope.cli`` only parses and dispatches.

The modules import what is heavy (JAX, MuJoCo, the viewer) inside ``run``, so that building
the parser stays cheap.
"""

from __future__ import annotations

from sigmascope.commands import hardware, inspect, listing, report, reproduce, rerun, robustness, run, view
from sigmascope.commands.common import UsageError

COMMANDS = {module.NAME: module for module in (listing, run, inspect, robustness, report, reproduce, view, rerun,
                                               hardware)}

__all__ = ["COMMANDS", "UsageError"]

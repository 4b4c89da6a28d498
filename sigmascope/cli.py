"""The ``sigmascope`` command: parse, check the optional parts a command needs, dispatch to its
module (``sigmascope.commands``), and turn a user's mistake into one line and an exit code.

Exit codes: 0 success, 1 a file that cannot be read or written (the system's refusal), 2 bad
usage or bad input (unknown names, impossible hyperparameters, malformed flags, a corrupt or
unknown-version run record, a landscape that returns NaN in a robustness study, an optional part
that is not installed), 130 interrupted, 141 the reader of our output went away (``| head``),
quietly, as git does. A user mistake never prints a traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
from pathlib import Path

from sigmascope.commands import COMMANDS, UsageError
from sigmascope.commands.common import parse_seeds

EXIT_DATA, EXIT_USAGE, EXIT_INTERRUPTED, EXIT_BROKEN_PIPE = 1, 2, 130, 141

__all__ = ["UsageError", "build_parser", "main", "parse_seeds"]


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse's own usage errors: message and exit 2, as usual
        self.print_usage(sys.stderr)
        self.exit(EXIT_USAGE, f"sigmascope: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    from sigmascope import __version__

    parser = _Parser(prog="sigmascope", description="See what evolution strategies really do.")
    parser.add_argument("--version", action="version", version=f"sigmascope {__version__}")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    commands.required = True
    for name, module in COMMANDS.items():
        module.add_arguments(commands.add_parser(name, help=module.HELP))
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        from sigmascope.extras import require

        for extra in COMMANDS[args.command].extras(args):  # before any work, not after it
            require(extra)
        import jax

        # Finite differences at epsilon 1e-7 need float64; the 2-D work costs nothing more.
        jax.config.update("jax_enable_x64", True)
        _enable_compilation_cache(jax)
        code = COMMANDS[args.command].run(args)
        sys.stdout.flush()  # a closed pipe shows here, inside the handlers, not at exit
        return code
    except KeyboardInterrupt:
        print("sigmascope: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        _silence_stdout()
        return EXIT_BROKEN_PIPE
    except Exception as error:  # user-caused errors get one line, never a traceback
        code = _exit_code(error)
        if code is None:
            raise
        print(f"sigmascope: error: {error}", file=sys.stderr)
        return code


def _silence_stdout() -> None:
    """The reader closed the pipe: drop what is still buffered, so the interpreter's final
    flush does not complain about it either."""
    with contextlib.suppress(OSError, ValueError):
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())


def _enable_compilation_cache(jax) -> None:
    """Keep compiled programs on disk: compilation dominates 2-D work, and a second run of the
    same command then skips it. SIGMASCOPE_CACHE_DIR moves the cache; set it empty to disable."""
    default = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "sigmascope" / "jax"
    folder = os.environ.get("SIGMASCOPE_CACHE_DIR", str(default))
    if not folder:
        return
    try:
        Path(folder).mkdir(parents=True, exist_ok=True)
    except OSError:
        return  # an unwritable cache only costs time
    jax.config.update("jax_compilation_cache_dir", folder)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.1)


def _exit_code(error: Exception) -> int | None:
    from sigmascope.extras import MissingExtraError
    from sigmascope.hardware.driver import RigError
    from sigmascope.landscapes import LandscapeError
    from sigmascope.names import UnknownNameError
    from sigmascope.optimizers import OptimizerError, RecordError
    from sigmascope.robustness import RobustnessError
    from sigmascope.robustness.report import ReportError
    from sigmascope.viewer.rerun_log import RerunError
    from sigmascope.viewer.server import ViewerError

    if isinstance(error, (UsageError, MissingExtraError, UnknownNameError, OptimizerError, LandscapeError, RecordError,
                          RobustnessError, ReportError, ViewerError, RerunError, RigError)):
        return EXIT_USAGE
    if isinstance(error, OSError):
        return EXIT_DATA
    return None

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
import gc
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


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The whole command line; with ``only`` (a command's name), the flags of that command alone:
    the others are listed with their help, and their flags (some built from the optimizers'
    declarations, which import JAX) are not made."""
    from sigmascope import __version__

    parser = _Parser(prog="sigmascope", description="See what evolution strategies really do.")
    parser.add_argument("--version", action="version", version=f"sigmascope {__version__}")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    commands.required = True
    for name, module in COMMANDS.items():
        sub = commands.add_parser(name, help=module.HELP)
        if only is None or name == only:
            module.add_arguments(sub)
    return parser


def _command_named(argv: list[str]) -> str:
    """The command an argument list names: its first word that is not a flag (the top level
    takes no flag with a value), or "" when there is none (``--help``, ``--version``)."""
    return next((word for word in argv if not word.startswith("-")), "")


def _value_of(argv: list[str], flag: str) -> str | None:
    """The value of ``flag`` in an argument list (``--flag V`` or ``--flag=V``), before parsing."""
    for index, word in enumerate(argv):
        if word == flag and index + 1 < len(argv):
            return argv[index + 1]
        if word.startswith(flag + "="):
            return word[len(flag) + 1:]
    return None


def _load_named_plugin(argv: list[str]) -> None:
    """The installed package's optimizer a ``run`` names (``--optimizer NAME``, or the run.json of
    ``--resume DIR``), loaded before the parser is built, so that its own hyperparameters have
    flags and its run.json's keys are known; nothing for a built-in name. A plug-in that does
    not load is left to the run, which says so in one line."""
    name = _value_of(argv, "--optimizer")
    resume = _value_of(argv, "--resume")
    if name is None and resume is not None:
        import json

        from sigmascope.commands.run_common import RUN_FILE, RUN_FILE_CAP

        try:  # the run file's own reading, checked, comes later: here only its optimizer's name
            with (Path(resume) / RUN_FILE).open("rb") as handle:
                name = json.loads(handle.read(RUN_FILE_CAP + 1)).get("optimizer")
        except (OSError, ValueError, AttributeError, RecursionError):
            return
    if not isinstance(name, str):
        return
    from sigmascope.optimizers import registry

    if name not in registry.CATALOG and name not in registry.ALIASES and name in registry.plugin_names():
        with contextlib.suppress(registry.PluginError):
            registry.resolve(name)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    named = _command_named(argv)
    if named == "run":
        _load_named_plugin(argv)
    args = build_parser(only=named if named in COMMANDS else "").parse_args(argv)
    try:
        from sigmascope.util.extras import require

        for extra in COMMANDS[args.command].extras(args):  # before any work, not after it
            require(extra)
        _configure_jax()
        with _app_dir(args):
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


def _app_dir(args):
    """--app-dir for the command (where a module:attribute's module is looked for first,
    ``landscapes.trusted``), and the folder before it again after it."""
    if not hasattr(args, "app_dir"):  # a command that takes no landscape spec
        return contextlib.nullcontext()
    from sigmascope.landscapes.trusted import looked_up_in

    return looked_up_in(args.app_dir)


def run(argv: list[str] | None = None) -> int:
    """The ``sigmascope`` command and ``python -m sigmascope``: ``main``, then the exit code.
    Before the interpreter's teardown the garbage collector's objects are frozen: its last
    collections over everything JAX built while a command computed (traced programs and their
    caches) took 0.6 s of a 6 s ``reproduce`` and free nothing an ending process needs. Objects
    are still freed by reference counting, atexit handlers run and streams are flushed. Not in
    ``main``, which tests and notebooks call many times in one process."""
    code = main(argv)
    gc.freeze()
    return code


def _silence_stdout() -> None:
    """The reader closed the pipe: drop what is still buffered, so the interpreter's final
    flush does not complain about it either."""
    with contextlib.suppress(OSError, ValueError):
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())


def _configure_jax() -> None:
    """float64 (finite differences at epsilon 1e-7 need it; the 2-D work costs nothing more) and
    compiled programs kept on disk (compilation dominates 2-D work, and a second run of the same
    command then skips it; every program, however quickly it compiles: a report's dozen small
    ones take 30-130 ms each to compile and a few to load), for every command that computes,
    without importing JAX for those that do not (``list``, ``inspect``, ``--help``): through the
    environment variables JAX reads when it is imported, or its config when it already is.
    SIGMASCOPE_CACHE_DIR moves the cache; set it empty to disable it."""
    settings: dict[str, object] = {"jax_enable_x64": True}
    default = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "sigmascope" / "jax"
    folder = os.environ.get("SIGMASCOPE_CACHE_DIR", str(default))
    if folder:
        try:
            Path(folder).mkdir(parents=True, exist_ok=True)
            settings.update(jax_compilation_cache_dir=folder, jax_persistent_cache_min_compile_time_secs=0.0)
        except OSError:
            pass  # an unwritable cache only costs time
    if "jax" in sys.modules:
        for name, value in settings.items():
            sys.modules["jax"].config.update(name, value)
    else:
        os.environ.update({name.upper(): "1" if value is True else str(value) for name, value in settings.items()})


# The errors a user causes (exit 2), by the module that defines each. Only modules already
# imported are looked at: an error of a class whose module was never imported cannot have been
# raised, and importing them to find out took 1.7 s (JAX) on the way to printing one line.
USER_ERRORS = {
    "sigmascope.commands.common": "UsageError", "sigmascope.util.extras": "MissingExtraError",
    "sigmascope.util.names": "UnknownNameError", "sigmascope.optimizers.base": "OptimizerError",
    "sigmascope.optimizers.records": "RecordError", "sigmascope.landscapes.base": "LandscapeError",
    "sigmascope.robustness.perturb": "RobustnessError", "sigmascope.robustness.report": "ReportError",
    "sigmascope.viewer.rerun_log": "RerunError", "sigmascope.viewer.server": "ViewerError",
    "sigmascope.hardware.errors": "RigError", "sigmascope.optimizers.registry": "PluginError",
}


def _exit_code(error: Exception) -> int | None:
    for module_name, class_name in USER_ERRORS.items():
        module = sys.modules.get(module_name)
        if module is not None and isinstance(error, getattr(module, class_name)):
            return EXIT_USAGE
    if isinstance(error, OSError):
        return EXIT_DATA
    return None

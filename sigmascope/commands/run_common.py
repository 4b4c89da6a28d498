"""The run file, seeds and outputs of ``sigmascope run`` (``commands.run``), which ``reproduce``
shares: the run file in ``--out`` (``RUN_FILE``), the seeds chosen, ``--log`` opened, and how a
run ends (the "wrote N run record(s)" line, ``--rerun``'s recording).

run.json may be someone else's (a shared folder), so ``read_run_file`` reads it as the command
line reads its flags: within bounds (``util.files.parse_json``), and each value checked by its
flag's own type and choices (``saved_value``), so that a crafted file is one line and exit 2,
never a traceback or a run of absurd size.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from sigmascope.commands import hyperparameters
from sigmascope.commands.common import UsageError, check_writable
from sigmascope.util.files import RefusedFile, parse_json, shared_mode, write_atomically, write_text

RUN_FILE = "run.json"  # in --out: what `run --resume` needs to run the same runs again
START_FILE = "start.npy"  # in --out: a warm start's theta (`run --theta`), which `run --resume` starts from
RUN_FILE_CAP = 32 * 2**20  # bytes: a run.json of ours is a few kB (a million seeds, 7 MB)
ALWAYS_SAVED = {"landscape", "optimizer", "iterations", "population_every", "mean_every", "seed", "seeds"}
NEVER_NULL = {"landscape", "optimizer", "iterations", "population_every", "mean_every"}  # they have defaults
SEED_LIMIT = 2**32
LONGEST_VALUE = 1000  # characters of one value's text: a name, a spec or a number is far shorter


def resumable() -> list[str]:
    """The arguments run.json keeps: what the runs are, not how they are run."""
    declared = [flag.dest for flag in hyperparameters.flags().values()]
    return ["landscape", "landscape_args", "optimizer", *declared, "iterations", "population_every", "mean_every",
            "seed", "seeds", "theta", "theta_sha256"]


def run_arguments(args) -> dict:
    """The values of ``resumable()`` in ``args``: run.json's content, and what a run's id is made of
    (a warm start by its file's name and sha256; the theta itself is kept in ``START_FILE``)."""
    return {key: str(value) if isinstance(value, Path) else value
            for key, value in ((key, getattr(args, key)) for key in resumable())}


def read_run_file(folder: Path, flags: dict[str, argparse.Action]) -> dict:
    """The run arguments of ``folder``'s run.json (every key of ``resumable()``), read within
    bounds and each value checked as its flag checks it (``flags``: the ``run`` parser's actions
    by dest). FileNotFoundError when there is none; any other fault is one ``UsageError`` naming
    the file (and the key)."""
    path = folder / RUN_FILE
    try:
        with path.open("rb") as handle:
            saved = parse_json(handle.read(RUN_FILE_CAP + 1), what=str(path), cap=RUN_FILE_CAP)
    except FileNotFoundError:
        raise
    except RefusedFile as error:
        raise UsageError(str(error)) from None
    except OSError as error:
        raise UsageError(f"cannot read {path}: {error.strerror or error}") from None
    # A flag added since the run file was written (an algorithm's new hyperparameter, landscape
    # arguments) was not given then: None. A key this version does not know is another program's.
    if not isinstance(saved, dict) or not set(saved) <= set(resumable()) or not ALWAYS_SAVED <= set(saved):
        raise UsageError(f"{path} is not a run file of this version of sigmascope")
    checked = {}
    for key in resumable():
        try:
            checked[key] = saved_value(key, saved.get(key), flags.get(key))
        except ValueError as error:
            raise UsageError(f"{path}: {key}: {error}") from None
    if checked["seed"] is not None and checked["seeds"] is not None:
        raise UsageError(f"{path}: seed and seeds: one or the other, as --seed and --seeds")
    if (checked["theta"] is None) != (checked["theta_sha256"] is None):
        raise UsageError(f"{path}: theta and theta_sha256: both (a warm start) or neither")
    return checked


def saved_value(key: str, value, action: argparse.Action | None):
    """run.json's ``value`` for ``key``, checked as its flag (``action``) checks the text it is
    given: its ``type`` applied to the value's text, its ``choices``; a switch is true or false,
    ``seeds`` a list of distinct integers in [0, 2^32), ``landscape_args`` an object. None (not
    given) where the flag has no default. ValueError saying what is wrong, in one line."""
    if key in ("theta", "theta_sha256"):  # theta_sha256 has no flag: run --theta computes it
        return None if value is None else _warm_start_value(key, value)
    flag = action.option_strings[0] if action.option_strings else key
    if value is None:
        if key in NEVER_NULL:
            raise ValueError(f"is null; {flag} always has a value")
        return None
    if key == "seeds":
        return _seeds(value)

    if key == "landscape_args":
        if not isinstance(value, dict):
            raise ValueError(f"must be a JSON object (of keyword arguments) or null, got {_shown(value)}")
        return value
    if action.nargs == 0:  # a switch (store_true): true when it was given
        if not isinstance(value, bool):
            raise ValueError(f"must be true or false, as the switch {flag}, got {_shown(value)}")
        return value
    if action.type is None and not isinstance(value, str):
        raise ValueError(f"must be a string, as {flag} takes, got {_shown(value)}")
    text = value if isinstance(value, str) else json.dumps(value)
    if len(text) > LONGEST_VALUE or not text.isprintable():
        raise ValueError(f"is not a value of {flag}: {_shown(value)}")
    value = _typed(action, text) if action.type is not None else text
    if action.choices is not None and value not in action.choices:
        raise ValueError(f"must be one of {', '.join(map(str, action.choices))}, as {flag} takes, got {value!r}")
    if key == "seed" and not 0 <= value < SEED_LIMIT:  # what _plan checks of --seed
        raise ValueError(f"must be an integer in [0, 2^32), got {value}")
    if key == "population_every" and value < 0:
        raise ValueError(f"must be >= 0, got {value}")
    return value


def _warm_start_value(key: str, value) -> str:
    """A warm start's file name as given (``theta``) or its sha256 in hex (``theta_sha256``)."""
    if key == "theta":
        if not isinstance(value, str) or not value or len(value) > LONGEST_VALUE or not value.isprintable():
            raise ValueError(f"must be the file name --theta was given, got {_shown(value)}")
    elif not isinstance(value, str) or len(value) != 64 or value.strip("0123456789abcdef"):
        raise ValueError(f"must be a sha256 digest (64 hex digits), got {_shown(value)}")
    return value


def _typed(action: argparse.Action, text: str):
    """``text`` through the flag's type, whose refusal is argparse's message (``--sigma big``)."""
    try:
        return action.type(text)
    except argparse.ArgumentTypeError as error:
        raise ValueError(str(error)) from None
    except (TypeError, ValueError):
        expected = "an integer" if action.type is int else f"a {getattr(action.type, '__name__', 'value')}"
        raise ValueError(f"expected {expected}, got {text!r}") from None


def _seeds(value) -> list[int]:
    if not isinstance(value, list) or not value:
        raise ValueError(f"must be a list of seeds, as --seeds gives, got {_shown(value)}")
    wrong = next((s for s in value if type(s) is not int or not 0 <= s < SEED_LIMIT), None)
    if wrong is not None:
        raise ValueError(f"must be integers in [0, 2^32), got {_shown(wrong)}")
    if len(set(value)) != len(value):
        raise ValueError("must be distinct, as --seeds gives them")
    return value


def _shown(value) -> str:
    """A value of run.json as JSON, cut short: an error message is one line."""
    text = json.dumps(value)
    return text if len(text) <= 60 else text[:57] + "..."


def chosen_seeds(args) -> list[int]:
    """``--seeds``, else ``--seed``, else seed 0."""
    return args.seeds if args.seeds is not None else [args.seed if args.seed is not None else 0]


def open_log(folder: Path | None):
    """The ``--log`` folder's writer (``sigmascope.scalar_log.ScalarLog``), or None without the
    flag; an unwritable folder is a usage error before any work."""
    if folder is None:
        return None
    from sigmascope.scalar_log import ScalarLog

    try:
        return ScalarLog(folder)
    except OSError as error:
        raise UsageError(f"cannot write to --log {folder}: {error.strerror or error}") from None


def open_outputs(args, start=None):
    """Once every check has passed: ``--out`` made writable, ``--log`` opened, run.json written,
    and ``start`` (a fresh run's ``warm_start.WarmStart``) as ``START_FILE``. The ``--log``
    writer, or None."""
    check_writable(args.out)
    log = open_log(args.log)
    if start is not None and args.resume is None:
        import numpy as np

        write_atomically(args.out / START_FILE, lambda handle: np.save(handle, start.theta, allow_pickle=False),
                         mode=shared_mode())
    write_text(args.out / RUN_FILE, json.dumps(run_arguments(args), indent=1))
    return log


def report_written(args, records: list, began: float, log=None) -> None:
    """The end of every run: how many records were written where and in how long (``began``, a
    ``time.perf_counter()``), where ``log``'s scalars went if it is given, and ``--rerun``'s
    recording of the records if asked for."""
    print(f"wrote {len(records)} run record(s) to {args.out} in {time.perf_counter() - began:.1f} s")
    if log is not None:
        print(f"scalars of {len(records)} run(s) in {args.log} ({log.formats})")
    if args.rerun:
        from sigmascope.viewer import rerun_log

        print(f"rerun recording {rerun_log.write(records, args.rerun)}")

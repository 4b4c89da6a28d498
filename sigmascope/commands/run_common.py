"""What ``sigmascope run``'s two ways of running share: the ES runs of ``commands.run`` and the
policy-gradient baselines of ``commands.policy_gradient`` (trpo, ppo). Both keep the same run
file in ``--out``, take the same seeds, open ``--log`` the same way and end the same way (the
"wrote N run record(s)" line, ``--rerun``'s recording). It lives in a module of its own so that
``run``, which hands trpo and ppo to ``policy_gradient``, is not imported back by it; ``reproduce``
opens its ``--log`` here too.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from sigmascope.commands import hyperparameters
from sigmascope.commands.common import UsageError, check_writable
from sigmascope.util.files import write_text

RUN_FILE = "run.json"  # in --out: what `run --resume` needs to run the same runs again


def resumable() -> list[str]:
    """The arguments run.json keeps: what the runs are, not how they are run."""
    declared = [flag.dest for flag in hyperparameters.flags().values()]
    return ["landscape", "landscape_args", "optimizer", *declared, "iterations", "population_every", "mean_every",
            "seed", "seeds"]


def run_arguments(args) -> dict:
    """The values of ``resumable()`` in ``args``: run.json's content, and what a run's id is made of."""
    return {key: getattr(args, key) for key in resumable()}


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


def open_outputs(args):
    """Once every check has passed: ``--out`` made writable, ``--log`` opened, run.json written.
    The ``--log`` writer, or None."""
    check_writable(args.out)
    log = open_log(args.log)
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

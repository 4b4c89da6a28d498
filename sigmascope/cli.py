"""The ``sigmascope`` command: wires landscapes, optimizers, records and recipes together.

Exit codes: 0 success, 1 a file that cannot be read or written (the system's refusal), 2 bad
usage or bad input (unknown names, impossible hyperparameters, malformed flags, a corrupt or
unknown-version run record, a landscape that returns NaN in a robustness study, an optional part
that is not installed), 130 interrupted, 141 the reader of our output went away (``| head``),
quietly, as git does. A user mistake never prints a traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import inspect
import json
import sys
import time
from pathlib import Path

from sigmascope.files import write_text

EXIT_DATA, EXIT_USAGE, EXIT_INTERRUPTED, EXIT_BROKEN_PIPE = 1, 2, 130, 141


class UsageError(Exception):
    """Bad usage detected after argument parsing; exits 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse's own usage errors: message and exit 2, as usual
        self.print_usage(sys.stderr)
        self.exit(EXIT_USAGE, f"sigmascope: error: {message}\n")


def parse_seeds(text: str) -> list[int]:
    """'3' -> [3]; '0-9' -> [0..9]; '0,2,5-7' -> [0, 2, 5, 6, 7]."""
    seeds: list[int] = []
    try:
        for part in text.split(","):
            part = part.strip()
            if "-" in part[1:]:
                low, high = part.split("-", 1) if not part.startswith("-") else (part, "")
                low_i, high_i = int(low), int(high)
                if high_i < low_i:
                    raise ValueError
                seeds.extend(range(low_i, high_i + 1))
            else:
                seeds.append(int(part))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"seeds must look like 3, 0-9 or 0,2,5-7 (non-negative integers), got {text!r}"
        ) from None
    if any(s < 0 for s in seeds) or len(set(seeds)) != len(seeds):
        raise argparse.ArgumentTypeError(f"seeds must be distinct non-negative integers, got {text!r}")
    return seeds


def _integer_in(text: str, low: int, high: int | None, expected: str) -> int:
    """An integer in [low, high] (no upper bound if None), else argparse's usage error."""
    try:
        value = int(text)
    except ValueError:
        value = None
    if value is None or value < low or (high is not None and value > high):
        raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}")
    return value


def _positive_int(text: str) -> int:
    return _integer_in(text, 1, None, "an integer >= 1")


def _number(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None


def build_parser() -> argparse.ArgumentParser:
    from sigmascope import __version__

    parser = _Parser(prog="sigmascope", description="See what evolution strategies really do.")
    parser.add_argument("--version", action="version", version=f"sigmascope {__version__}")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    commands.required = True

    commands.add_parser("list", help="list every registered landscape and optimizer")

    run = commands.add_parser("run", help="run one optimizer on one landscape, one record per seed")
    run.add_argument("--landscape", help="landscape name (see `sigmascope list`); required unless --resume")
    run.add_argument("--optimizer", help="optimizer name (see `sigmascope list`); required unless --resume")
    run.add_argument("--sigma", type=_number, help="ES: search distribution spread (parameter units)")
    run.add_argument("--learning-rate", type=_number, help="step size of the update rule")
    run.add_argument("--momentum", type=_number, help="heavy-ball momentum of the sgd rule, in [0, 1)")
    run.add_argument("--population", type=_positive_int, help="ES: candidates per iteration (even)")
    run.add_argument("--iterations", type=_positive_int, default=1000, help="iterations (default 1000)")
    run.add_argument("--update", choices=("sgd", "momentum", "adam", "fromage", "normalized"), help="update rule (default sgd)")
    run.add_argument("--shaping", choices=("none", "centered_ranks", "z_score"), help="ES fitness shaping")
    run.add_argument("--weight-decay", type=_number, help="ES: L2 coefficient (Salimans 2017: 0.005)")
    run.add_argument("--epsilon", type=_number, help="finite differences: step (default 1e-7)")
    run.add_argument("--alpha", type=_number, help="Guided-ES: weight of the full space, in [0, 1]")
    run.add_argument("--beta", type=_number, help="Guided-ES: scale of the gradient estimate")
    run.add_argument("--subspace", type=_positive_int, help="Guided-ES: k, surrogate gradients kept")
    run.add_argument("--radius", type=_number, help="DGS-ES: mean smoothing radius r")
    run.add_argument("--order", type=_positive_int, help="DGS-ES: Gauss-Hermite points per direction")
    run.add_argument("--gamma", type=_number, help="DGS-ES: gradient norm that triggers a rotation")
    run.add_argument("--truncation", type=_positive_int, help="GA: parents kept per generation")
    run.add_argument("--elite-candidates", type=_positive_int, metavar="K",
                     help="GA: individuals re-evaluated to pick the elite (Such et al.: 10)")
    run.add_argument("--elite-episodes", type=_positive_int, metavar="E",
                     help="GA: evaluations of each candidate; 1 (default) turns re-evaluation off (Such et al.: 30)")
    run.add_argument("--diagonal", action="store_true", default=None,
                     help="CMA-ES: the separable (diagonal) variant, for many parameters")
    run.add_argument("--mean-learning-rate", type=_number,
                     help="CMA-ES: learning rate of the mean, c_m (pycma's CMA_cmean; default 1)")
    run.add_argument("--scheme", choices=("central", "forward"), help="finite differences scheme")
    run.add_argument("--population-every", type=int, default=0, metavar="K",
                     help="keep the population of every K-th iteration in the record (0: none)")
    run.add_argument("--mean-every", type=_positive_int, default=1, metavar="K",
                     help="keep the mean of every K-th iteration only (for many parameters)")
    seeds = run.add_mutually_exclusive_group()
    seeds.add_argument("--seed", type=int, help="one seed (default 0)")
    seeds.add_argument("--seeds", type=parse_seeds, help="several seeds: 0-9 or 0,2,5-7")
    run.add_argument("--out", type=Path, help="folder for the run records (and run.json, checkpoints/)")
    run.add_argument("--resume", type=Path, metavar="DIR",
                     help="continue the runs of an earlier `run --out DIR` from their checkpoints")
    run.add_argument("--checkpoint-every", type=_positive_int, default=20, metavar="N",
                     help="ask/tell runs: a checkpoint every N iterations, and on Ctrl-C (default 20)")
    _backend_flags(run)
    run.add_argument("--rerun", type=Path, metavar="FILE.rrd", help="also write the runs as a rerun recording")
    run.add_argument("--view", action="store_true",
                     help="stream the runs into the browser viewer while they run (2-D landscapes), then serve them")
    run.add_argument("--view-port", type=_port, default=8080, help="the viewer's port (default 8080)")
    run.add_argument("--view-host", default="127.0.0.1", help="the viewer's interface (default 127.0.0.1)")

    inspect = commands.add_parser("inspect", help="summarize a run record")
    inspect.add_argument("record", type=Path)
    inspect.add_argument("--json", action="store_true", help="print one JSON object")

    robust = commands.add_parser(
        "robustness", help="perturb each run's final mean: Lehman's robustness score and more")
    robust.add_argument("runs", nargs="+", type=Path, metavar="RUN_OR_DIR", help="run records or folders of them")
    _study_flags(robust, sigma_required=True)
    robust.add_argument("--out", type=Path, metavar="FILE", help="write the results as JSON to FILE")
    robust.add_argument("--json", action="store_true", help="print the results as JSON")

    report = commands.add_parser("report", help="one self-contained HTML report of runs: landscapes, curves, robustness")
    report.add_argument("runs", nargs="+", type=Path, metavar="RUN_OR_DIR", help="run records or folders of them")
    report.add_argument("--out", required=True, type=Path, metavar="FILE.html", help="the report (a .json sidecar beside it)")
    report.add_argument("--png", type=Path, metavar="DIR", help="also every figure as PNG in DIR (kaleido, Chromium)")
    report.add_argument("--title", help="the report's title")
    _study_flags(report, sigma_required=False)

    rerun = commands.add_parser("rerun", help="write runs as a rerun recording (.rrd), no viewer needed")
    rerun.add_argument("runs", nargs="+", type=Path, metavar="RUN_OR_DIR", help="run records or folders of them")
    rerun.add_argument("--out", required=True, type=Path, metavar="FILE.rrd", help="the recording")
    rerun.add_argument("--connect", nargs="?", const="rerun+http://127.0.0.1:9876/proxy", metavar="URL",
                       help="also stream to a rerun viewer already running there (default: the local one)")
    rerun.add_argument("--no-episodes", action="store_true", help="do not replay MuJoCo runs' final policies")

    view = commands.add_parser("view", help="the browser viewer of runs (viser), on this machine only unless --host")
    view.add_argument("runs", nargs="+", type=Path, metavar="RUN_OR_DIR", help="run records or folders of them")
    view.add_argument("--port", type=_port, default=8080, help="port (default 8080; the next free one if taken; 0: any)")
    view.add_argument("--host", default="127.0.0.1",
                      help="interface to listen on (default 127.0.0.1; 0.0.0.0 shows the viewer to your network)")
    view.add_argument("--copies", type=int, default=4, choices=range(0, 9), metavar="K",
                      help="MuJoCo runs: perturbed copies of the policy beside it (0-8, default 4)")

    hardware = commands.add_parser("hardware", help="the physical pendulum: emulate a rig, check one")
    rig_commands = hardware.add_subparsers(dest="hardware_command", metavar="ACTION", required=True)
    emulate = rig_commands.add_parser("emulate", help="an emulated rig on a pseudo-terminal, until Ctrl-C")
    emulate.add_argument("--corrupt-rate", type=_fraction, default=0.0, help="probability a sent byte is altered")
    emulate.add_argument("--drop-rate", type=_fraction, default=0.0, help="probability a sent frame is lost")
    emulate.add_argument("--stall-at", type=_number, help="the firmware stops reading at this time (s)")
    emulate.add_argument("--stall-for", type=_number, default=0.2, help="for this long (s, default 0.2)")
    emulate.add_argument("--unplug-at", type=_number, help="the line goes dead at this time (s)")
    emulate.add_argument("--reboot-at", type=_number, help="the firmware reboots at this time (s)")
    emulate.add_argument("--seed", type=int, default=0, help="seed of the faults and the sensor noise")
    check = rig_commands.add_parser("check", help="INFO, sensor sanity and round-trip latency of a rig")
    check.add_argument("--port", required=True, help="the serial port (e.g. /dev/ttyACM0, or an emulator's)")
    check.add_argument("--pings", type=_positive_int, default=200, help="round trips to time (default 200)")
    check.add_argument("--json", action="store_true", help="print one JSON object")
    train = rig_commands.add_parser("train", help="train the swing-up on a rig, checkpointed after every episode")
    where = train.add_mutually_exclusive_group(required=True)
    where.add_argument("--port", help="the rig's serial port")
    where.add_argument("--emulate", action="store_true", help="on an emulated rig started for the purpose")
    train.add_argument("--optimizer", choices=("guided-es", "vanilla-es"), default="guided-es",
                       help="kurenkov2021's Guided-ES (JAX twin surrogate) or vanilla ES, with its hyperparameters")
    train.add_argument("--surrogate", choices=("steps", "gradient"), default="steps",
                       help="Guided-ES's surrogate: 10 steps of its own rule in the twin (Algorithm 2) or its raw gradient")
    train.add_argument("--iterations", type=_positive_int, default=50, help="iterations (default 50)")
    train.add_argument("--episode-steps", type=_positive_int, default=500, help="control steps per episode (default 500)")
    train.add_argument("--rate", type=_number, default=100.0, help="control rate, Hz (default 100)")
    train.add_argument("--current-limit", type=_positive_int, default=1000, help="host's current limit, mA")
    train.add_argument("--seed", type=int, default=0, help="seed of the start policy and the optimizer")
    train.add_argument("--out", required=True, type=Path, help="folder for the checkpoint, the log and the journal")

    reproduce = commands.add_parser("reproduce", help="reproduce a paper's figures")
    reproduce.add_argument("paper", help="paper: kurenkov2021, kurenkov2021-massspring, lehman2018, "
                                         "lehman2018-humanoid or maheswaranathan2019")
    reproduce.add_argument("--out", required=True, type=Path, help="folder for records and pictures")
    reproduce.add_argument("--seeds", type=parse_seeds, help="seeds (default: the recipe's)")
    _backend_flags(reproduce)
    reproduce.add_argument("--iterations", type=_positive_int, help="override the recipe's budget (iterations; real episodes per run for kurenkov2021, "
                                "simulations per ES run for kurenkov2021-massspring)")
    return parser


def _backend_flags(parser) -> None:
    parser.add_argument("--backend", choices=("local", "ray"), default=None,
                        help="who evaluates the populations: this process (default) or Ray actors")
    parser.add_argument("--address", metavar="ADDR",
                        help="Ray: join this cluster (auto, or the head's host:port); default a local Ray")
    parser.add_argument("--workers", type=_positive_int, metavar="N",
                        help="Ray: actors of one CPU each (default: every CPU Ray has)")


def _backend(args):
    """The backend the flags ask for (a context manager); Ray flags without --backend ray mean Ray."""
    from sigmascope.optimizers.backends import LocalBackend

    wants_ray = args.backend == "ray" or (args.backend is None and (args.address or args.workers))
    if args.backend == "local" and (args.address or args.workers):
        raise UsageError("--address and --workers apply to --backend ray")
    if not wants_ray:
        return LocalBackend()
    from sigmascope.optimizers.ray_backend import RayBackend

    return RayBackend(address=args.address, workers=args.workers)


def _fraction(text: str) -> float:
    value = _number(text)
    if not 0 <= value <= 1:
        raise argparse.ArgumentTypeError(f"expected a probability in [0, 1], got {text!r}")
    return value


def _port(text: str) -> int:
    return _integer_in(text, 0, 65535, "a port number in 0..65535")


def _baseline(text: str):
    if text in ("zero", "start"):
        return text
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected zero, start or a number, got {text!r}") from None


def _study_flags(parser, sigma_required: bool) -> None:
    """The perturbation-study flags shared by ``robustness`` and ``report``."""
    parser.add_argument("--sigma", type=_number, required=sigma_required,
                        help="perturbation scale, parameter units" + ("" if sigma_required else " (default 0.05)"))
    parser.add_argument("--perturbations", type=_positive_int, default=1000, help="N perturbations (default 1000)")
    parser.add_argument("--repeats", type=_positive_int, default=1,
                        help="evaluations per point, stochastic landscapes (default 1)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the perturbations (default 0)")
    parser.add_argument("--per-layer", action="store_true",
                        help="policies: scale each layer's perturbation by that layer's rms (sigma is then relative)")
    parser.add_argument("--baseline", type=_baseline, default=None, metavar="zero|start|F",
                        help="the fitness that counts as no performance: zero (Lehman's score, the default "
                             "where fitness is positive), start (each run's fitness at its start), or a number")


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        from sigmascope.extras import require

        for extra in _extras_needed(args):  # before any work, not after it
            require(extra)
        import jax

        # Finite differences at epsilon 1e-7 need float64; the 2-D work costs nothing more.
        jax.config.update("jax_enable_x64", True)
        _enable_compilation_cache(jax)
        code = COMMANDS[args.command](args)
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


def _extras_needed(args) -> list[str]:
    """The optional parts a command line needs, beyond what its landscape asks for when built."""
    needed = {"view": ["viewer"], "rerun": ["rerun"]}.get(args.command, [])
    if args.command == "run":
        needed += ["viewer"] * bool(args.view) + ["rerun"] * bool(args.rerun)
    if args.command == "report" and args.png:
        needed.append("png")
    if args.command in ("run", "reproduce") and (args.backend == "ray" or args.address or args.workers):
        needed.append("ray")
    if args.command == "hardware" and args.hardware_command in ("check", "train"):
        needed.append("hardware")
    return needed


def _silence_stdout() -> None:
    """The reader closed the pipe: drop what is still buffered, so the interpreter's final
    flush does not complain about it either."""
    import os

    with contextlib.suppress(OSError, ValueError):
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())


def _enable_compilation_cache(jax) -> None:
    """Keep compiled programs on disk: compilation dominates 2-D work, and a second run of the
    same command then skips it. SIGMASCOPE_CACHE_DIR moves the cache; set it empty to disable."""
    import os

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
    from sigmascope.landscapes import LandscapeError, UnknownNameError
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


def cmd_list(args) -> int:
    from sigmascope import landscapes, optimizers
    from sigmascope.optimizers.registry import ALIASES

    print("landscapes:")
    for name in landscapes.names():
        tags = ", ".join(sorted(landscapes.tags(name)))
        print(f"  {name:18s} {landscapes.describe(name)}  [{tags}]")
    print("optimizers:")
    aliases = {v: k for k, v in ALIASES.items()}
    for name in optimizers.names():
        alias = f" (alias {aliases[name]})" if name in aliases else ""
        print(f"  {name:18s} {optimizers.resolve(name).description}{alias}")
    return 0


# Constructor argument -> the `sigmascope run` flag that sets it.
RUN_FLAGS = {
    "sigma": "--sigma",
    "learning_rate": "--learning-rate",
    "momentum": "--momentum",
    "population_size": "--population",
    "update": "--update",
    "shaping": "--shaping",
    "weight_decay": "--weight-decay",
    "epsilon": "--epsilon",
    "scheme": "--scheme",
    "alpha": "--alpha",
    "beta": "--beta",
    "subspace": "--subspace",
    "radius": "--radius",
    "order": "--order",
    "gamma": "--gamma",
    "truncation": "--truncation",
    "diagonal": "--diagonal",
    "mean_learning_rate": "--mean-learning-rate",
    "elite_candidates": "--elite-candidates",
    "elite_episodes": "--elite-episodes",
}


def _hyperparameters(args, optimizer_class) -> dict:
    """Flags to constructor arguments; flags that do not apply are usage errors."""
    import dataclasses

    fields = {f.name for f in dataclasses.fields(optimizer_class)}
    if not optimizer_class.uses_update_rule:
        fields -= {"learning_rate", "momentum", "update"}
    chosen = {k: getattr(args, flag[2:].replace("-", "_")) for k, flag in RUN_FLAGS.items()}
    chosen = {k: v for k, v in chosen.items() if v is not None}
    wrong = [RUN_FLAGS[k] for k in chosen if k not in fields]
    if wrong:
        takes = sorted(flag for k, flag in RUN_FLAGS.items() if k in fields)
        raise UsageError(
            f"{', '.join(wrong)} does not apply to {optimizer_class.name}; it takes {', '.join(takes)}"
        )
    return chosen


RUN_FILE = "run.json"  # in --out: what `run --resume` needs to run the same runs again
RESUMABLE = ("landscape", "optimizer", *RUN_FLAGS.values(), "--iterations", "--population-every", "--mean-every",
             "--seed", "--seeds")


def _run_arguments(args) -> dict:
    keys = [flag.lstrip("-").replace("-", "_") for flag in RESUMABLE]
    return {key: getattr(args, key) for key in keys}


def _resumed(args):
    """``args`` with the runs' own arguments read from --resume DIR's run.json; the backend and
    the checkpoint interval may change (the records do not depend on them)."""
    if args.resume is None:
        if not args.landscape or not args.optimizer or args.out is None:
            raise UsageError("run needs --landscape, --optimizer and --out (or --resume DIR)")
        return args
    given = [flag for flag in ("--landscape", "--optimizer", "--out")
             if getattr(args, flag[2:]) is not None]
    if given:
        raise UsageError(f"--resume takes the runs from {args.resume / RUN_FILE}; drop {', '.join(given)}")
    try:
        saved = json.loads((args.resume / RUN_FILE).read_text())
    except FileNotFoundError:
        raise UsageError(f"{args.resume} holds no {RUN_FILE}: not the --out of a `sigmascope run`") from None
    except (OSError, ValueError) as error:
        raise UsageError(f"cannot read {args.resume / RUN_FILE}: {error}") from None
    expected = set(_run_arguments(args))
    if not isinstance(saved, dict) or set(saved) != expected:
        raise UsageError(f"{args.resume / RUN_FILE} is not a run file of this version of sigmascope")
    vars(args).update(saved, out=args.resume)
    return args


def cmd_run(args) -> int:
    from sigmascope import landscapes, optimizers
    from sigmascope.optimizers.records import RecordError, RunRecord, find_records

    args = _resumed(args)
    landscape = landscapes.get(args.landscape)
    optimizer_class = optimizers.resolve(args.optimizer)
    optimizer = optimizer_class(**_hyperparameters(args, optimizer_class))
    seeds = args.seeds if args.seeds is not None else [args.seed if args.seed is not None else 0]
    if any(not 0 <= s < 2**32 for s in seeds):
        raise UsageError("seeds must be integers in [0, 2^32)")
    if args.population_every < 0:
        raise UsageError("--population-every must be >= 0")
    _check_writable(args.out)
    if args.view and args.resume:
        raise UsageError("--view streams fresh runs; resume without it, then `sigmascope view` the records")
    write_text(args.out / RUN_FILE, json.dumps(_run_arguments(args), indent=1))
    done = set()
    if args.resume:  # seeds whose record of this very run (every hyperparameter, the budget) is written
        wanted = {**optimizer.config(), "iterations": args.iterations}
        for path in find_records([args.out]):
            try:
                record = RunRecord.load(path)
            except RecordError:
                continue
            if record.landscape["name"] == landscape.name and all(
                    record.optimizer.get(key) == value for key, value in wanted.items()):
                done.add(record.seed)
    todo = [seed for seed in seeds if seed not in done]
    if done:
        print(f"resuming: {len(done)} of {len(seeds)} run(s) already finished")
    console = _console()
    began = time.perf_counter()
    backend = _backend(args)
    # Pure JAX on both sides: one compiled call (seconds; no checkpoints), unless Ray is asked for.
    fused = landscape.pure_jax and optimizer.jittable and backend.name == "local"
    records = []

    def finished(record):
        path = record.save(args.out / _record_name(record))
        checkpoint = _checkpoint_path(args, record.seed)
        checkpoint.unlink(missing_ok=True)
        with contextlib.suppress(OSError):  # the folder goes when its last checkpoint does
            checkpoint.parent.rmdir()
        records.append(record)
        print(f"{path}  final fitness {record.final_fitness:.6g}  expected {record.final_expected_fitness:.6g}"
              f"  at {_point(record.final_mean)}")
        for event in record.run.get("backend", {}).get("events", []):
            print(f"  iteration {event['iteration']}: {event['event']}")

    with backend:
        if not todo:
            print("every run is finished already")
        elif args.view:
            live_records, live_port = _run_live(args, optimizer, landscape, todo, backend)
            for record in live_records:
                finished(record)
        elif fused:
            with console.status(
                f"{len(todo)} run(s) of {optimizer.name} on {landscape.name}, {args.iterations} "
                "iterations, as one compiled call"
            ):
                fused_records = optimizers.run_fused(
                    optimizer, landscape, args.iterations, seeds=todo,
                    population_every=args.population_every, mean_every=args.mean_every,
                )
            for record in fused_records:
                finished(record)
        else:
            with _progress(console) as progress:
                for seed in todo:
                    task = progress.add_task(f"seed {seed}", total=args.iterations)
                    checkpoint = _checkpoint_path(args, seed)
                    try:
                        record = optimizers.run(  # a fresh landscape: a stateful one's state is the run's own
                            optimizer, landscapes.get(args.landscape), args.iterations, seed=seed,
                            population_every=args.population_every, mean_every=args.mean_every,
                            progress=lambda done, total, task=task: progress.update(task, completed=done),
                            backend=backend, checkpoint=checkpoint, checkpoint_every=args.checkpoint_every,
                        )
                    except KeyboardInterrupt:
                        print(f"interrupted; continue with: sigmascope run --resume {args.out}", file=sys.stderr)
                        raise
                    finished(record)
    print(f"wrote {len(records)} run record(s) to {args.out} in {time.perf_counter() - began:.1f} s")
    if args.rerun:
        from sigmascope.viewer import rerun_log

        print(f"rerun recording {rerun_log.write(records, args.rerun)}")
    if args.view:  # the runs are over: their whole timelines, until Ctrl-C
        from sigmascope.viewer.server import view_runs

        # On the live view's port, so that the open page reconnects to it.
        return _serve(view_runs([(str(r.seed), r) for r in records], host=args.view_host, port=live_port))
    return 0


def _checkpoint_path(args, seed: int) -> Path:
    """``OUT/checkpoints/<run>-seed<S>.ckpt.npz``: named by the run's arguments too, so that
    another run into the same folder neither trips over this one's checkpoints nor takes them."""
    import hashlib

    arguments = {k: v for k, v in _run_arguments(args).items() if k not in ("seed", "seeds")}
    run = hashlib.sha256(json.dumps(arguments, sort_keys=True).encode()).hexdigest()[:8]
    return args.out / "checkpoints" / f"{run}-seed{seed}.ckpt.npz"


LIVE_WAIT = 10.0  # s the live view waits for a browser before the runs start


def _run_live(args, optimizer, landscape, seeds, backend):
    """The runs one after another through the ask/tell runner, each iteration sent to the browser."""
    from sigmascope import optimizers
    from sigmascope.viewer.live_view import LiveView
    from sigmascope.viewer.server import start

    if landscape.dimension != 2 or landscape.box is None:
        raise UsageError(f"--view streams runs on 2-D landscapes; {landscape.name} is not one "
                         "(run without it; `sigmascope view` replays the records of MuJoCo tasks)")
    server = start(args.view_host, args.view_port)
    port = server.get_port()
    try:
        live = LiveView(server, landscape)
        print(f"sigmascope viewer: http://{args.view_host}:{port}  (live; waiting up to "
              f"{LIVE_WAIT:.0f} s for a browser)", flush=True)
        deadline = time.monotonic() + LIVE_WAIT
        while not server.get_clients() and time.monotonic() < deadline:
            time.sleep(0.1)
        records = []
        for seed in seeds:
            live.begin(f"seed {seed}")
            records.append(optimizers.run(optimizer, landscape, args.iterations, seed=seed,
                                          population_every=args.population_every, mean_every=args.mean_every,
                                          watch=live, backend=backend))
            live.end()
    finally:
        server.stop()  # the port goes to the viewer of the finished runs
    return records, port


def cmd_rerun(args) -> int:
    from sigmascope.viewer import rerun_log

    runs = [record for _, record in _load_runs(args.runs)]
    path = rerun_log.write(runs, args.out, connect=args.connect, episodes=not args.no_episodes)
    print(f"wrote {path} ({len(runs)} runs{', streamed to ' + args.connect if args.connect else ''})")
    return 0


def cmd_inspect(args) -> int:
    from sigmascope.optimizers import RunRecord

    if args.record.is_dir():
        raise UsageError(f"{args.record} is a folder; inspect takes one run record (*.run.npz)")
    record = RunRecord.load(args.record)
    summary = record.summary()
    if args.json:
        print(json.dumps(summary))
        return 0
    config = {k: v for k, v in summary["config"].items() if k != "name"}
    print(f"run record  {args.record}")
    print(f"landscape   {summary['landscape']}")
    print(f"optimizer   {summary['optimizer']}  " + " ".join(f"{k}={v}" for k, v in config.items()))
    print(f"seed        {summary['seed']}")
    print(f"iterations  {summary['iterations']}   evaluations {summary['evaluations']}"
          f"   non-finite fitness {summary['nonfinite']}")
    print(f"start       {_point(record.mean_trajectory[0])}")
    print(f"final mean  {_point(record.final_mean)}")
    print(f"final fitness at the mean {summary['final_fitness']}")
    print(f"final expected fitness    {summary['final_expected_fitness']}")
    print(f"runner      {record.run.get('runner')}  ({record.run.get('wall_time')})")
    return 0


def cmd_reproduce(args) -> int:
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    from sigmascope import recipes
    from sigmascope.extras import require

    recipe = recipes.get(args.paper)
    for extra in getattr(recipe, "EXTRAS", ()):
        require(extra)
    # Recipes of ask/tell runs take a backend; the others are compiled JAX calls in this process.
    takes_backend = "backend" in inspect.signature(recipe.run_all).parameters
    if not takes_backend and (args.backend == "ray" or args.address or args.workers):
        raise UsageError(f"{args.paper} runs as compiled JAX calls in this process; --backend ray applies to "
                         "the recipes of MuJoCo tasks (lehman2018-humanoid, kurenkov2021)")
    _check_writable(args.out)
    console = _console()
    began = time.perf_counter()
    seeds = args.seeds if args.seeds is not None else list(recipe.DEFAULT_SEEDS)
    iterations = args.iterations or recipe.ITERATIONS
    console.print(f"[bold]{recipe.TITLE}[/bold]")
    console.print(
        f"{len(recipe.configurations())} configurations x {len(seeds)} seeds, "
        f"{iterations} {getattr(recipe, 'BUDGET', 'iterations')}"
    )
    columns = (
        TextColumn("{task.description:44s}"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
        TimeElapsedColumn(), TextColumn("eta"), TimeRemainingColumn(),
    )
    with Progress(*columns, console=console) as bar:
        task = bar.add_task("starting", total=recipe.work_units(seeds))

        def progress(message: str, done: int) -> None:
            if message:
                if not console.is_terminal:  # logs get one line per stage instead of a bar
                    console.print(f"  [{time.perf_counter() - began:6.1f} s] {message}")
                bar.update(task, description=message)
            bar.advance(task, done)

        with _backend(args) as backend:
            backend_option = {"backend": backend} if takes_backend else {}
            results = recipe.run_all(seeds=seeds, iterations=iterations, progress=progress, **backend_option)
        written = recipe.write(results, args.out, progress=progress)
    summary = args.out / "summary.json"
    write_text(summary, json.dumps(recipe.summarize(results), indent=1))
    console.print(f"wrote {len(written['records'])} run records under {args.out}/")
    for picture in written["pictures"]:
        console.print(f"picture  {picture}")
    console.print(f"summary  {summary}")
    if getattr(recipe, "REPORT", None):
        from sigmascope.robustness import report

        console.print(f"  [{time.perf_counter() - began:6.1f} s] robustness studies and the report")
        loaded = [(str(path), record) for path, (_, record) in zip(written["records"], results)]
        built = report.build(loaded, title=recipe.TITLE, **recipe.REPORT)
        page = report.write(built, args.out / "report.html")
        for line in built.summary:
            console.print(line, markup=False)
        console.print(f"report   {page['html']}  ({page['bytes'] / 1e6:.1f} MB)")
    console.print(f"done in {time.perf_counter() - began:.1f} s")
    return 0


def _load_runs(paths: list[Path]):
    """(path, record) for every record in the files and folders; one clear error otherwise."""
    from sigmascope.optimizers import RunRecord, find_records

    for path in paths:
        if not path.exists():
            raise UsageError(f"{path} does not exist")
    files = find_records(paths)
    if not files:
        raise UsageError(f"no run records (*.run.npz) in {', '.join(map(str, paths))}")
    return [(path, RunRecord.load(path)) for path in files]


def _interrupt(*_signal) -> None:
    raise KeyboardInterrupt


def _until_interrupted() -> None:
    """Sleep until Ctrl-C or SIGTERM (raised as KeyboardInterrupt), even where a shell started
    the process with SIGINT ignored (a background job): how a server is stopped."""
    import signal

    signal.signal(signal.SIGINT, _interrupt)
    signal.signal(signal.SIGTERM, _interrupt)
    while True:
        time.sleep(3600)


def cmd_view(args) -> int:
    """Serve the runs to a browser until Ctrl-C (or SIGTERM)."""
    from sigmascope.viewer.server import view_runs

    viewer = view_runs(_load_runs(args.runs), host=args.host, port=args.port, copies=args.copies)
    if viewer.skipped:
        print(f"not shown (neither 2-D nor MuJoCo): {', '.join(viewer.skipped)}", flush=True)
    return _serve(viewer)


def _serve(viewer) -> int:
    """Print the viewer's URL and keep it up until Ctrl-C or SIGTERM; then close it."""
    try:
        print(f"sigmascope viewer: {viewer.url}  ({', '.join(viewer.views)}; Ctrl-C to stop)", flush=True)
        _until_interrupted()
    except KeyboardInterrupt:  # the way to stop a server: not an error
        print("sigmascope viewer: stopped", flush=True)
        return 0
    finally:
        viewer.close()


def cmd_hardware(args) -> int:
    if args.hardware_command == "emulate":
        return _hardware_emulate(args)
    if args.hardware_command == "train":
        return _hardware_train(args)
    return _hardware_check(args)


def _hardware_train(args) -> int:
    """Guided-ES (or vanilla ES) on a rig, one episode at a time; resumes from --out."""
    import contextlib

    from sigmascope.hardware import rig as rig_task
    from sigmascope.hardware.driver import Rig
    from sigmascope.hardware.emulator import Emulator
    from sigmascope.hardware.train import train
    from sigmascope.landscapes.mujoco import pendulum
    from sigmascope.landscapes.mujoco.policy import Policy
    from sigmascope.recipes import kurenkov2021

    method = next(m for m in kurenkov2021.METHODS if m.slug == args.optimizer)
    _check_writable(args.out)
    with contextlib.ExitStack() as stack:
        port = args.port
        if args.emulate:
            port = stack.enter_context(Emulator()).path
            print(f"emulated rig on {port}", flush=True)
        rig = stack.enter_context(Rig(port, args.out / "journal", current_limit_ma=args.current_limit).session())
        rig.reset(rest_time=0.5)
        rig.zero()  # hanging at rest is phi = 0, the task's frame
        policy = Policy.mlp(2 * pendulum.HISTORY, pendulum.HIDDEN, 1, squash=True)
        task = rig_task.RigTask(rig, policy, steps=args.episode_steps, rate_hz=args.rate)
        rule, rule_name = method.simulator_rule()  # Algorithm 2's steps take the run's own rule
        landscape = rig_task.make(task, surrogate=args.surrogate, simulator_rule=rule, simulator_rule_name=rule_name)
        costs = train(landscape, method.optimizer(), args.iterations, args.out, seed=args.seed,
                      start=policy.initial(seed=args.seed), progress=lambda line: print(line, flush=True))
    print(f"cost of the mean by iteration: {', '.join(f'{c:.4g}' for c in costs)}")
    print(f"{task.episodes} episodes this session; checkpoint and log in {args.out}")
    return 0


def _hardware_emulate(args) -> int:
    """Run an emulated rig until Ctrl-C or SIGTERM; on the way out, one JSON line of what happened."""
    from sigmascope.hardware.emulator import Emulator, EmulatorOptions

    options = EmulatorOptions(corrupt_rate=args.corrupt_rate, drop_rate=args.drop_rate, stall_at=args.stall_at,
                              stall_for=args.stall_for, unplug_at=args.unplug_at, reboot_at=args.reboot_at,
                              seed=args.seed)
    emulator = Emulator(options)
    path = emulator.start()
    try:
        print(f"emulated rig on {path}  (boot id {emulator.device.boot_id:08x}; Ctrl-C to stop)", flush=True)
        _until_interrupted()
    except KeyboardInterrupt:
        return 0
    finally:
        emulator.stop()
        print(json.dumps({"events": emulator.events[:1000], "event_count": len(emulator.events),
                          "last_received_us": emulator.last_received_us, "zero_current_us": emulator.zero_current_us,
                          "device_time_us": emulator.now_us, "rejected_frames": emulator.receiver.rejected_total}),
              flush=True)


def _hardware_check(args) -> int:
    from sigmascope.hardware.check import check

    result = check(args.port, pings=args.pings)
    if args.json:
        print(json.dumps(result, indent=1))
        return 0
    info = result["info"]
    print(f"rig on {args.port}: protocol {info['protocol']}, firmware {info['firmware'] >> 8}.{info['firmware'] & 0xFF}, "
          f"boot id {info['boot_id']:08x}")
    print(f"  encoder {info['counts_per_rev']} counts/rev, current limit {info['current_limit_ma']} mA, "
          f"tick {info['tick_rate_hz']} Hz, watchdog {info['watchdog_ms']} ms")
    sensors = result["sensors"]
    print(f"  at rest: position {sensors['position']} counts, velocity {sensors['velocity']} counts/s, "
          f"current {sensors['measured_ma']} mA: {'ok' if sensors['sane'] else 'NOT SANE: ' + sensors['why']}")
    latency = result["round_trip_ms"]
    print(f"  round trip over {args.pings} pings: median {latency['median']:.2f} ms, p99 {latency['p99']:.2f} ms, "
          f"max {latency['max']:.2f} ms; {result['rejected_frames']} corrupt frames")
    return 0 if sensors["sane"] else 1


def cmd_robustness(args) -> int:
    from sigmascope.robustness import runs as robust

    if args.sigma is not None and not args.sigma > 0:
        raise UsageError(f"--sigma must be > 0, got {args.sigma:g}")
    loaded = _load_runs(args.runs)
    studied = robust.study_runs([(str(path), record) for path, record in loaded], [args.sigma],
                                args.perturbations, args.repeats, args.seed, args.baseline, args.per_layer)
    entries = [per_sigma[0][0] for per_sigma in studied]
    if len(entries) == 1:
        result = entries[0]
    else:
        rows = robust.methods(entries)
        result = {"runs": entries, "methods": rows, "comparisons": robust.comparisons(rows, seed=args.seed)}
    text = json.dumps(result, indent=1)
    if args.out:
        write_text(args.out, text)
    if args.json:
        print(text)
        return 0
    for entry in entries:
        shown = "undefined" if entry["score"] is None else f"{entry['score']:.4f}"
        print(f"{entry['file']}\n  {entry['label']} seed {entry['seed']} on {entry['landscape']}: score {shown}  "
              f"unperturbed {entry['unperturbed']:.6g}  median {entry['median']:.6g}  "
              f"keeping >= 50 %: {_share(entry['keeping']['0.5'])}")
        if entry["score"] is None:
            print(f"  ({entry['note']})")
    print(f"sigma {args.sigma:g}, {args.perturbations} perturbations, {entries[0]['repeats']} repeat(s) each"
          + (f"; wrote {args.out}" if args.out else ""))
    return 0


def cmd_report(args) -> int:
    from sigmascope.robustness import report

    sigma = 0.05 if args.sigma is None else args.sigma
    if not sigma > 0:
        raise UsageError(f"--sigma must be > 0, got {sigma:g}")
    if args.out.suffix.lower() not in (".html", ".htm"):
        raise UsageError(f"--out must name an .html file, got {args.out}")
    if args.out.is_dir():
        raise UsageError(f"--out {args.out} is a folder; give a file name such as {args.out / 'report.html'}")
    began = time.perf_counter()
    loaded = [(str(path), record) for path, record in _load_runs(args.runs)]
    built = report.build(loaded, sigma=sigma, perturbations=args.perturbations, repeats=args.repeats,
                         seed=args.seed, baseline="auto" if args.baseline is None else args.baseline, title=args.title,
                         per_layer=args.per_layer)
    written = report.write(built, args.out, args.png)
    print("\n".join(built.summary))
    print(f"report   {written['html']}  ({written['bytes'] / 1e6:.1f} MB, {len(built.figures)} figures)")
    print(f"numbers  {written['json']}")
    if args.png:
        print(f"pictures {len(written['pngs'])} PNG files in {args.png}")
    print(f"done in {time.perf_counter() - began:.1f} s")
    return 0


def _share(value) -> str:
    return "undefined" if value is None else f"{100 * value:.1f} %"


def _record_name(record) -> str:
    """e.g. donut_openai-es_sigma0.16_lr0.005_3fa2c1_seed0: readable knobs, then a short hash
    of the whole configuration, so different runs never overwrite each other in one folder
    (and re-running the same configuration and seed replaces its record)."""
    import hashlib

    config = record.optimizer
    parts = [record.landscape["name"], config["name"]]
    if config.get("sigma") is not None:
        parts.append(f"sigma{config['sigma']:g}")
    if config.get("learning_rate") is not None:
        parts.append(f"lr{config['learning_rate']:g}")
    if config.get("momentum"):
        parts.append(f"momentum{config['momentum']:g}")
    described = json.dumps([record.landscape, config], sort_keys=True)
    parts.append(hashlib.sha256(described.encode()).hexdigest()[:6])
    return "_".join(parts + [f"seed{record.seed}"])


def _check_writable(folder: Path) -> None:
    """Fail before the work, not after it: the folder must exist or be creatable, and writable."""
    if folder.exists() and not folder.is_dir():
        raise UsageError(f"--out {folder} exists and is not a folder")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        probe = folder / ".sigmascope-write-test"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as error:
        raise UsageError(f"cannot write to --out {folder}: {error.strerror or error}") from None


def _point(values) -> str:
    """A parameter vector for humans: all of a 2-D point, a summary of a policy's weights."""
    import numpy as np

    values = np.asarray(values, dtype=float)
    if values.size <= 4:
        return "(" + ", ".join(f"{v:.4f}" for v in values) + ")"
    shown = ", ".join(f"{v:.4f}" for v in values[:3])
    return f"({shown}, ... {values.size} values, norm {np.linalg.norm(values):.4f})"


def _console():
    from rich.console import Console

    return Console(highlight=False)


def _progress(console):
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    return Progress(
        TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
        TimeRemainingColumn(), console=console,
    )


COMMANDS = {
    "list": cmd_list,
    "run": cmd_run,
    "inspect": cmd_inspect,
    "robustness": cmd_robustness,
    "report": cmd_report,
    "reproduce": cmd_reproduce,
    "view": cmd_view,
    "rerun": cmd_rerun,
    "hardware": cmd_hardware,
}

"""What several commands share: the usage error, value parsers for flags, the backend and study
flags, loading runs, checking output folders and files before the work (and removing a folder a
refused command made), serving a viewer, and printing for people."""

from __future__ import annotations

import argparse
import contextlib
import time
from collections.abc import Iterator
from pathlib import Path

# Printing for people: here too, where every command has imported it from.
from sigmascope.commands.printing import console, point, progress_bars, share  # noqa: F401


class UsageError(Exception):
    """Bad usage detected after argument parsing; exits 2."""


# -- values of flags (argparse's usage error, exit 2, on a bad one) ------------------------------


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


def integer_in(text: str, low: int, high: int | None, expected: str) -> int:
    """An integer in [low, high] (no upper bound if None), else argparse's usage error."""
    try:
        value = int(text)
    except ValueError:
        value = None
    if value is None or value < low or (high is not None and value > high):
        raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}")
    return value


def positive_int(text: str) -> int:
    return integer_in(text, 1, None, "an integer >= 1")


def number(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None


def fraction(text: str) -> float:
    value = number(text)
    if not 0 <= value <= 1:
        raise argparse.ArgumentTypeError(f"expected a probability in [0, 1], got {text!r}")
    return value


def port(text: str) -> int:
    return integer_in(text, 0, 65535, "a port number in 0..65535")


def baseline(text: str):
    if text in ("zero", "start"):
        return text
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected zero, start or a number, got {text!r}") from None


# -- flags several commands take ----------------------------------------------------------------


def add_backend_flags(parser) -> None:
    parser.add_argument("--backend", choices=("local", "ray"), default=None,
                        help="who evaluates the populations: this process (default) or Ray actors")
    parser.add_argument("--address", metavar="ADDR",
                        help="Ray: join this cluster (auto, or the head's host:port); default a local Ray")
    parser.add_argument("--workers", type=positive_int, metavar="N",
                        help="Ray: actors of one CPU each (default: every CPU Ray has)")


def wants_ray(args) -> bool:
    return args.backend == "ray" or (args.backend is None and bool(args.address or args.workers))


def backend(args):
    """The backend the flags ask for (a context manager); Ray flags without --backend ray mean Ray."""
    from sigmascope.optimizers.backends import LocalBackend

    if args.backend == "local" and (args.address or args.workers):
        raise UsageError("--address and --workers apply to --backend ray")
    if not wants_ray(args):
        return LocalBackend()
    from sigmascope.optimizers.ray_backend import RayBackend

    return RayBackend(address=args.address, workers=args.workers)


def add_study_flags(parser, sigma_required: bool, sigma_default: bool = True) -> None:
    """The perturbation-study flags shared by ``robustness`` and ``report`` (``sigma_default``:
    the help names report's default sigma)."""
    parser.add_argument("--sigma", type=number, required=sigma_required,
                        help="perturbation scale, parameter units" + (" (default 0.05)" if sigma_default else ""))
    parser.add_argument("--perturbations", type=positive_int, default=1000, help="N perturbations (default 1000)")
    parser.add_argument("--repeats", type=positive_int, default=1,
                        help="evaluations per point, stochastic landscapes (default 1)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the perturbations (default 0)")
    parser.add_argument("--per-layer", action="store_true",
                        help="policies: scale each layer's perturbation by that layer's rms (sigma is then relative)")
    parser.add_argument("--baseline", type=baseline, default=None, metavar="zero|start|F",
                        help="the fitness that counts as no performance: zero (Lehman's score, the default "
                             "where fitness is positive), start (each run's fitness at its start), or a number")


def dynamics_factors(text: str) -> dict:
    """--dynamics: factor -> (low, high) (``robustness.dynamics.parse_factors``)."""
    from sigmascope.robustness.dynamics import parse_factors

    try:
        return parse_factors(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def add_dynamics_flags(parser, purpose: str) -> None:
    """The dynamics-study flags shared by ``robustness`` and ``report`` (the defaults are
    ``robustness.dynamics``'s, written here so that building the parser imports nothing)."""
    parser.add_argument("--dynamics", type=dynamics_factors, metavar="FACTOR=LOW:HIGH,...",
                        help=f"{purpose} (MuJoCo tasks): factors mass, friction, damping, gain, gravity (scales), "
                             "obs_noise, action_noise (stds), delay (control steps), push (N s), each with a range "
                             "or alone for its default: a sweep per factor and a domain-randomized score")
    parser.add_argument("--points", type=positive_int, default=9,
                        help="--dynamics: values per factor's sweep (default 9)")
    parser.add_argument("--episodes", type=positive_int, default=10,
                        help="--dynamics: episodes per value (default 10); the randomized score takes points x "
                             "episodes random worlds")


def landscape_arguments(text: str) -> dict:
    """--landscape-args: a JSON object of keyword arguments."""
    import json

    try:
        value = json.loads(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(f"expected a JSON object, got {text!r} ({error})") from None
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError(f"expected a JSON object such as '{{\"hidden\": [16]}}', got {text!r}")
    return value or None  # {}: no arguments


def add_landscape_flags(parser, required: str = "") -> None:
    parser.add_argument("--landscape", metavar="SPEC",
                        help="a built-in name (see `sigmascope list`), module:attribute (a Landscape or a function "
                             "returning one; its module is looked for in --app-dir first, then on the Python path), "
                             "gym:ENV_ID, jax:ENV_ID (classic control in JAX), gymnax:ENV_ID (extra gymnax), or an "
                             "installed package's landscape" + required)
    parser.add_argument("--landscape-args", type=landscape_arguments, metavar="JSON",
                        help="keyword arguments of a module:attribute, gym:, jax: or gymnax: landscape, as a "
                             "JSON object (`sigmascope list gym:` lists them)")


def add_trust_flag(parser) -> None:
    """--trust: the code a file may name (a record never makes sigmascope import code on its own word),
    and --app-dir: where that code, and a --landscape module:attribute, is looked for first."""
    parser.add_argument("--trust", action="append", default=[], metavar="MODULE:ATTR",
                        help="import this module:attribute (or gym:module:ENV_ID) landscape when a record or run.json "
                             "names it; without it, files that name code to import are refused (repeatable)")
    parser.add_argument("--app-dir", type=app_folder, default=None, metavar="DIR",
                        help="look for the module of a module:attribute (or gym:module:ENV_ID) landscape in DIR "
                             "first, then on the Python path, as uvicorn does (default: the current folder)")


def app_folder(text: str) -> Path:
    """--app-dir: a folder that is there, made absolute."""
    if not Path(text).is_dir():
        raise argparse.ArgumentTypeError(f"{text} is not a folder")
    return Path(text).resolve()


def trust_named(args) -> None:
    """The specs the user named on the command line (``--trust``, ``--landscape``) may be imported."""
    from sigmascope.landscapes import LandscapeError, trust

    for spec in getattr(args, "trust", None) or []:
        try:
            trust(spec)
        except LandscapeError as error:  # the flag's value is the user's to fix
            raise UsageError(f"--trust {spec}: {error}") from None


def add_runs_argument(parser, points: bool = False) -> None:
    """The runs a command reads; with ``points``, also solutions found elsewhere (``--theta``)."""
    add_trust_flag(parser)
    if not points:
        parser.add_argument("runs", nargs="+", type=Path, metavar="RUN_OR_DIR", help="run records or folders of them")
        return
    parser.add_argument("runs", nargs="*", type=Path, metavar="RUN_OR_DIR",
                        help="run records or folders of them (or none, with --theta)")
    parser.add_argument("--theta", type=Path, action="append", metavar="FILE",
                        help="a solution found elsewhere, as a one-point run: a .npy vector, an .npz (its array "
                             "theta) or a run record's final mean; evaluated on --landscape (repeatable)")
    add_landscape_flags(parser)


# -- files --------------------------------------------------------------------------------------


def load_runs(paths: list[Path], args=None):
    """(path, record) for every record in the files and folders; one clear error otherwise.
    ``args``: the command's flags, whose ``--trust`` specs records may then name."""
    from sigmascope.optimizers import RunRecord, find_records

    trust_named(args)

    for path in paths:
        if not path.exists():
            raise UsageError(f"{path} does not exist")
    files = find_records(paths)
    if not files:
        raise UsageError(f"no run records (*.run.npz) in {', '.join(map(str, paths))}")
    return [(path, RunRecord.load(path)) for path in files]


def load_runs_and_points(args):
    """(name, record) for the runs given and for every ``--theta`` point (a one-point record on
    ``--landscape``, or on a run record's own landscape when the point is its final mean)."""
    from sigmascope import landscapes
    from sigmascope.optimizers.point import load_point, point_record

    if args.landscape is None and args.landscape_args is not None:
        raise UsageError("--landscape-args go with --landscape")
    if args.landscape is not None and not args.theta:
        raise UsageError("--landscape names the landscape of --theta points; give --theta FILE")
    trust_named(args)  # before any file is read: the runs', and a --theta record's own landscape
    runs = [(str(path), record) for path, record in load_runs(args.runs)] if args.runs else []
    named = landscapes.get(args.landscape, args.landscape_args) if args.landscape is not None and args.theta else None
    for index, path in enumerate(args.theta or []):
        if not path.exists():
            raise UsageError(f"{path} does not exist")
        # Refused before the file is read, or read against the named landscape's dimension.
        if named is None and not path.name.endswith(".run.npz"):
            raise UsageError(f"--theta {path}: give --landscape SPEC, the landscape to evaluate it on")
        theta, record = load_point(path, None if named is None else named.dimension)
        if named is not None:  # each point on a landscape of its own, as made for it
            landscape = named if index == 0 else landscapes.get(args.landscape, args.landscape_args)
        else:  # a run record's final mean, on its own landscape
            landscape = landscapes.for_record(record)
        runs.append((str(path), point_record(landscape, theta, source=str(path), label=path.stem)))
    if not runs:
        raise UsageError("give run records or folders of them, or --theta FILE with --landscape SPEC")
    return runs


def check_writable(folder: Path) -> None:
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


def check_output_file(path: Path, suffixes: tuple[str, ...] = (), flag: str = "--out",
                      example: str = "results.json") -> None:
    """Fail before the work, not after it: ``path`` must name a file that can be written whole
    (``files.write_atomically`` renames a temporary file over it): not a folder or a device, in a
    folder that exists or can be made, and writable. Nothing is created here. ``suffixes``: the
    endings the file must have (the first is named in the error); ``example``: a file name to
    suggest when ``path`` is a folder."""
    import os

    if path.is_dir():
        raise UsageError(f"{flag} {path} is a folder; give a file name such as {path / example}")
    if suffixes and path.suffix.lower() not in suffixes:
        raise UsageError(f"{flag} must name an {suffixes[0]} file, got {path}")
    if path.exists() and not path.is_file():
        raise UsageError(f"{flag} {path} is not a regular file; give the name of a file to write")
    folder = path.parent
    while not folder.exists() and folder != folder.parent:  # the nearest folder that is there
        folder = folder.parent
    if not folder.is_dir():
        raise UsageError(f"{flag} {path} cannot be written: {folder} is a file, not a folder")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise UsageError(f"cannot write to {flag} {path}: {folder} is not writable")


@contextlib.contextmanager
def removed_if_refused(folder: Path | None, own: tuple[str, ...] = ()) -> Iterator[None]:
    """A folder the block makes (``check_writable``, a log's), with any of its parents it makes,
    is removed again when the block is refused (any error but Ctrl-C) while it holds nothing but
    the files named in ``own`` (the command's own, such as run.json) and empty folders: a refused
    command leaves no empty --out behind. A folder that was there before is never touched, nor
    one with anything else in it; after Ctrl-C everything stays (``run --resume`` reads run.json)."""
    top = None  # the outermost folder that is not there yet
    if folder is not None:
        for candidate in (folder, *folder.parents):
            if candidate.exists() or candidate.is_symlink():
                break
            top = candidate
    try:
        yield
    except Exception:
        if top is not None:
            _remove_unused(top, {folder / name for name in own})
        raise


def _remove_unused(top: Path, own: set[Path]) -> None:
    def unused(entry: Path) -> bool:
        if entry.is_symlink():
            return False
        if entry.is_dir():
            return all(unused(inner) for inner in entry.iterdir())
        return entry in own and entry.is_file()

    def remove(entry: Path) -> None:
        if entry.is_dir():
            for inner in entry.iterdir():
                remove(inner)
            entry.rmdir()
        else:
            entry.unlink()

    try:
        if top.is_dir() and unused(top):
            remove(top)
    except OSError:
        pass  # what cannot be removed stays; the refusal is what the user needs to read


# -- servers ------------------------------------------------------------------------------------


def _interrupt(*_signal) -> None:
    raise KeyboardInterrupt


def until_interrupted() -> None:
    """Sleep until Ctrl-C or SIGTERM (raised as KeyboardInterrupt), even where a shell started
    the process with SIGINT ignored (a background job): how a server is stopped."""
    import signal

    signal.signal(signal.SIGINT, _interrupt)
    signal.signal(signal.SIGTERM, _interrupt)
    while True:
        time.sleep(3600)


def serve(viewer) -> int:
    """Print the viewer's URL and keep it up until Ctrl-C or SIGTERM; then close it."""
    try:
        print(f"sigmascope viewer: {viewer.url}  ({', '.join(viewer.views)}; Ctrl-C to stop)", flush=True)
        until_interrupted()
    except KeyboardInterrupt:  # the way to stop a server: not an error
        print("sigmascope viewer: stopped", flush=True)
        return 0
    finally:
        viewer.close()

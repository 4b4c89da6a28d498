"""``sigmascope rerun RUN... --out FILE.rrd``: runs as a rerun recording, no viewer needed."""

from __future__ import annotations

from pathlib import Path

from sigmascope.commands.common import UsageError, add_runs_argument, check_output_file, load_runs

NAME = "rerun"
HELP = "write runs as a rerun recording (.rrd), no viewer needed"


def add_arguments(parser) -> None:
    add_runs_argument(parser)
    parser.add_argument("--out", required=True, type=Path, metavar="FILE.rrd", help="the recording")
    parser.add_argument("--connect", nargs="?", const="rerun+http://127.0.0.1:9876/proxy", metavar="URL",
                        help="also stream to a rerun viewer already running there (default: the local one)")
    parser.add_argument("--no-episodes", action="store_true", help="do not replay MuJoCo runs' final policies")


def extras(args) -> list[str]:
    return ["rerun"]


def run(args) -> int:
    from sigmascope.viewer import rerun_log

    check_output_file(args.out, example="runs.rrd")
    loaded = load_runs(args.runs, args)
    runs = [record for _, record in loaded]
    landscapes = [_landscape(path, record) for path, record in loaded]  # every one before anything is written
    path = rerun_log.write(runs, args.out, connect=args.connect, episodes=not args.no_episodes, landscapes=landscapes)
    print(f"wrote {path} ({len(runs)} runs{', streamed to ' + args.connect if args.connect else ''})")
    return 0


def _landscape(path: Path, record):
    """The landscape ``record`` ran on; a record whose landscape cannot be made is refused by
    its file's name (of many records, the user must know which one to leave out)."""
    from sigmascope.landscapes import LandscapeError, for_record
    from sigmascope.util.names import UnknownNameError

    try:
        return for_record(record)
    except (LandscapeError, UnknownNameError) as error:
        raise UsageError(f"{path}: {error}") from None

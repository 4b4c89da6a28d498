"""``sigmascope view RUN...``: the browser viewer of runs (viser), until Ctrl-C or SIGTERM. It
listens on 127.0.0.1 unless ``--host`` says otherwise, and answers only its own pages and
programs (``viewer.server``: Origin and Host checks)."""

from __future__ import annotations

from sigmascope.commands.common import add_runs_argument, load_runs_and_points, port, serve

NAME = "view"
HELP = "the browser viewer of runs (viser), on this machine only unless --host"


def add_arguments(parser) -> None:
    add_runs_argument(parser, points=True)
    parser.add_argument("--port", type=port, default=8080,
                        help="port (default 8080; if taken, the next free one, and it says so; 0: any)")
    parser.add_argument("--host", default="127.0.0.1",
                        help="interface to listen on (default 127.0.0.1; 0.0.0.0 shows the viewer to your network, "
                             "with a warning)")
    parser.add_argument("--copies", type=int, default=4, choices=range(0, 9), metavar="K",
                        help="MuJoCo runs: perturbed copies of the policy beside it (0-8, default 4)")


def extras(args) -> list[str]:
    return ["viewer"]


def run(args) -> int:
    from sigmascope.viewer.server import view_runs

    viewer = view_runs(load_runs_and_points(args), host=args.host, port=args.port, copies=args.copies)
    if viewer.skipped:
        print(f"not shown (neither 2-D nor MuJoCo): {', '.join(viewer.skipped)}", flush=True)
    return serve(viewer)

"""The browser viewer's server: a viser server on loopback holding one view per landscape (a
2-D landscape's runs, ``viewer.landscape_view``; a MuJoCo task's, ``viewer.mujoco_view``).

viser listens on every interface unless told otherwise (its default host is 0.0.0.0), so
``start`` always passes a host, 127.0.0.1 unless the user asks for another. viser also takes the
next free port when the asked one is busy, without saying so: the URL printed is the port
actually bound.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

from sigmascope.extras import require
from sigmascope.landscapes.registry import for_record
from sigmascope.optimizers.records import RunRecord
from sigmascope.viewer.landscape_view import LandscapeView
from sigmascope.viewer.mujoco_view import MujocoView

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8080


class ViewerError(ValueError):
    """Runs the viewer cannot show (the command line reports it in one line)."""


def start(host: str = DEFAULT_HOST, port: int = DEFAULT_PORT):
    """A viser server bound to ``host`` (port 0: any free port), z up, quiet."""
    require("viewer")
    import viser

    server = viser.ViserServer(host=host, port=port, verbose=False)
    server.scene.set_up_direction("+z")
    return server


@dataclass
class Viewer:
    """A running server and its views; ``url`` is where a browser finds it."""

    server: object
    host: str
    views: dict[str, LandscapeView | MujocoView] = field(default_factory=dict)
    skipped: list[str] = field(default_factory=list)  # landscapes of runs it cannot draw

    @property
    def port(self) -> int:
        return int(self.server.get_port())

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}"

    def show(self, name: str) -> None:
        """Show the landscape ``name``'s view and hide the others."""
        if name not in self.views:
            raise ViewerError(f"no view of {name!r}; views: {', '.join(self.views)}")
        for view_name, view in self.views.items():
            view.set_visible(view_name == name)
        position, look_at = self.views[name].camera()
        self.server.initial_camera.position, self.server.initial_camera.look_at = position, look_at
        for client in self.server.get_clients().values():  # and those already watching
            client.camera.position, client.camera.look_at = position, look_at

    def close(self) -> None:
        for view in self.views.values():
            view.close()
        self.server.stop()


def view_runs(runs: Sequence[tuple[str, RunRecord]], host: str = DEFAULT_HOST, port: int = DEFAULT_PORT,
              copies: int = 4) -> Viewer:
    """Start a server showing ``(source, record)`` runs: one view per landscape (2-D landscapes:
    ``LandscapeView``; MuJoCo tasks: ``MujocoView`` with ``copies`` perturbed copies), the first
    shown, a dropdown to switch when there are several."""
    groups: dict[str, list[tuple[str, RunRecord]]] = {}
    landscapes = {}
    skipped = set()
    for source, record in runs:
        landscape = for_record(record)
        drawable = (landscape.dimension == 2 and landscape.box is not None) or landscape.replayable
        if not drawable:
            skipped.add(landscape.name)
            continue
        groups.setdefault(landscape.name, []).append((source, record))
        landscapes.setdefault(landscape.name, landscape)
    if not groups:
        raise ViewerError(f"none of these runs can be shown ({', '.join(sorted(skipped))}): the viewer shows "
                          "runs on 2-D landscapes and on MuJoCo tasks")
    server = start(host, port)
    viewer = Viewer(server, host, skipped=sorted(skipped))
    try:
        for name, group in groups.items():
            landscape = landscapes[name]
            if landscape.dimension == 2 and landscape.box is not None:
                viewer.views[name] = LandscapeView(server, landscape, group)
            else:
                viewer.views[name] = MujocoView(server, landscape, group, copies=copies)
        names = list(viewer.views)
        if len(names) > 1:
            chooser = server.gui.add_dropdown("landscape", tuple(names), initial_value=names[0])
            chooser.on_update(lambda _event: viewer.show(chooser.value))
        viewer.show(names[0])
    except BaseException:
        viewer.close()
        raise
    return viewer

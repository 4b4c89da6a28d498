"""An optimization streamed into the browser while it runs (``sigmascope run --view``).

The runner calls the view with every iteration (``optimizers.loop.Iteration``); the scene shows
the landscape's relief (as ``LandscapeView`` does), each seed's mean trajectory so far, its mean,
its sigma ring and its current population, and a readout. The scene is sent at most
``FRAMES_PER_SECOND`` times a second, and always at a run's last iteration, so a fast run is
not slowed down by drawing every one of its iterations.
"""

from __future__ import annotations

import time

import numpy as np

from sigmascope.landscapes.base import Landscape
from sigmascope.optimizers.loop import Iteration
from sigmascope.viewer.landscape_view import Relief, ring

FRAMES_PER_SECOND = 30
ROOT = "/live"


class LiveView:
    def __init__(self, server, landscape: Landscape):
        self.server, self.relief = server, Relief(landscape)
        self.width = self.relief.width
        server.scene.add_mesh_trimesh(f"{ROOT}/surface", self.relief.mesh())
        self.readout = server.gui.add_markdown(f"**{landscape.name}**: waiting for the first iteration")
        self.runs: list[dict] = []
        self._last_sent = 0.0
        position, look_at = self.relief.camera()
        server.initial_camera.position, server.initial_camera.look_at = position, look_at

    def begin(self, label: str) -> None:
        """A new run (a seed): its own colour and handles."""
        from matplotlib import colormaps

        index = len(self.runs)
        colour = tuple(int(255 * c) for c in colormaps["tab10"](index % 10)[:3])
        scene, name = self.server.scene, f"{ROOT}/runs/{index}"
        self.runs.append({
            "label": label, "colour": colour, "path": [], "fitness": [],
            "line": scene.add_line_segments(f"{name}/trajectory", np.zeros((1, 2, 3), np.float32), colour,
                                            thickness=3.0, thickness_units="screen"),
            "mean": scene.add_icosphere(f"{name}/mean", radius=0.015 * self.width, color=colour),
            "ring": scene.add_line_segments(f"{name}/sigma", np.zeros((1, 2, 3), np.float32), colour,
                                            thickness=1.5, thickness_units="screen"),
            "population": scene.add_point_cloud(f"{name}/population", np.zeros((1, 3), np.float32), colors=colour,
                                                point_size=0.012 * self.width, precision="float32"),
        })

    def __call__(self, iteration: Iteration) -> None:
        """Take one iteration of the current run; draw it if a frame is due."""
        run = self.runs[-1]
        run["path"].append(np.asarray(iteration.mean, dtype=float))
        run["fitness"].append(iteration.fitness_at_mean)
        run["latest"] = iteration
        now = time.monotonic()
        if now - self._last_sent >= 1 / FRAMES_PER_SECOND:
            self._last_sent = now
            self._draw(run)

    def end(self) -> None:
        """The current run is over: draw its last iteration."""
        if self.runs and "latest" in self.runs[-1]:
            self._draw(self.runs[-1])

    def _draw(self, run: dict) -> None:
        iteration = run["latest"]
        points = self.relief.lifted(np.array(run["path"]), np.array(run["fitness"]))
        with self.server.atomic():
            if len(points) > 1:
                run["line"].points = np.stack([points[:-1], points[1:]], axis=1)
            run["mean"].position = tuple(float(c) for c in points[-1])
            run["ring"].points = ring(points[-1], iteration.sigma)
            if len(iteration.candidates):
                run["population"].points = self.relief.lifted(iteration.candidates, iteration.fitness)
            self.readout.content = (f"**{run['label']}**, iteration {iteration.t}: fitness at the mean "
                                    f"{iteration.fitness_at_mean:.4g}, expected fitness "
                                    f"{iteration.expected_fitness:.4g}")

"""The browser view of runs on a 2-D landscape (viser): what Lehman et al. (2018), Figures 2-6,
show as still pictures, as a scene to turn around and a timeline to play.

- The fitness surface as a mesh coloured by fitness (viridis), or flat as a heatmap.
- Every run's mean trajectory as a line on the surface, one colour per configuration, seeds
  in lighter shades; a sphere at its mean at the current iteration.
- The population of the current iteration as points (the record's kept population nearest
  at or before it: recipes keep every 50th), at the height of their fitness.
- The sigma neighbourhood around each mean: a ring of radius sigma (one standard deviation of
  an isotropic search distribution, in parameter units).
- A timeline: an iteration slider, play/pause, playback speed (iterations per second), a
  checkbox per run to show or hide it, and a readout of the iteration, the fitness at the
  mean and the expected fitness of every shown run.

Heights: z = HEIGHT x (f - f_min) / (f_max - f_min) x the box's width, with f_min and f_max the
grid's range, so every landscape's relief has the same proportion. Viewers read run records and
landscapes only; they never train.
"""

from __future__ import annotations

import threading
from collections import defaultdict
from dataclasses import dataclass, field

import numpy as np

from sigmascope.landscapes.base import Landscape
from sigmascope.optimizers.records import RunRecord
from sigmascope.viewer.player import Player, View

GRID = 120  # surface resolution per axis: 14k vertices, smooth enough, quick to send
HEIGHT = 0.35  # relief as a share of the box's width
RING_POINTS = 48


@dataclass
class RunLayer:
    """One run's handles in the scene, and the data they show."""

    label: str
    record: RunRecord
    colour: tuple[int, int, int]
    path: np.ndarray  # (T + 1, 2) mean trajectory, iteration by iteration
    handles: dict = field(default_factory=dict)
    toggle: object = None

    @property
    def visible(self) -> bool:
        return self.toggle is None or bool(self.toggle.value)


def colours_for(records: list[RunRecord]) -> list[tuple[int, int, int]]:
    """tab10 by configuration (label); each further seed of a configuration a lighter shade."""
    from matplotlib import colormaps

    palette = colormaps["tab10"]
    labels = list(dict.fromkeys(record.label for record in records))
    seen: dict[str, int] = defaultdict(int)
    out = []
    for record in records:
        base = np.array(palette(labels.index(record.label) % 10)[:3])
        shade = min(0.6, 0.12 * seen[record.label])
        seen[record.label] += 1
        out.append(tuple(int(255 * c) for c in base + (1 - base) * shade))
    return out


def trajectory(record: RunRecord) -> np.ndarray:
    """The mean at iterations 0..T (T + 1, 2); kept means every k iterations are held between."""
    means = record.mean_trajectory
    if "mean_iterations" not in record.arrays:
        return means
    kept = np.append(record.arrays["mean_iterations"], record.iterations)
    index = np.searchsorted(kept, np.arange(record.iterations + 1), side="right") - 1
    return means[np.maximum(index, 0)]


class Relief:
    """A 2-D landscape's fitness as scene geometry: the grid, heights, the coloured mesh."""

    def __init__(self, landscape: Landscape):
        if landscape.dimension != 2 or landscape.box is None:
            raise ValueError(f"{landscape.name!r} is not a 2-D landscape with a plotting box")
        self.landscape = landscape
        self.xs, self.ys, self.values = landscape.grid(GRID)
        finite = self.values[np.isfinite(self.values)]
        self.low, self.high = float(finite.min()), float(finite.max())
        (x0, x1), _ = landscape.box
        self.width = x1 - x0
        self.flat = False  # heatmap mode: everything at height 0

    def height(self, fitness) -> np.ndarray:
        """Scene height of fitness values (0 everywhere in heatmap mode)."""
        fitness = np.asarray(fitness, dtype=float)
        if self.flat:
            return np.zeros_like(fitness)
        span = self.high - self.low if self.high > self.low else 1.0
        scaled = (np.clip(np.nan_to_num(fitness, nan=self.low), self.low, self.high) - self.low) / span
        return HEIGHT * self.width * scaled

    def mesh(self):
        import trimesh
        from matplotlib import colormaps

        gx, gy = np.meshgrid(self.xs, self.ys)
        z = self.height(self.values)
        vertices = np.stack([gx.ravel(), gy.ravel(), z.ravel()], axis=1)
        n = len(self.xs)
        i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1))
        a = (j * n + i).ravel()
        faces = np.concatenate([np.stack([a, a + 1, a + n + 1], 1), np.stack([a, a + n + 1, a + n], 1)])
        span = self.high - self.low if self.high > self.low else 1.0
        shade = (np.nan_to_num(self.values, nan=self.low).ravel() - self.low) / span
        colours = (255 * np.asarray(colormaps["viridis"](shade))).astype(np.uint8)
        return trimesh.Trimesh(vertices, faces, vertex_colors=colours, process=False)

    def lifted(self, xy: np.ndarray, fitness: np.ndarray) -> np.ndarray:
        """Points a little above the surface, so lines are not buried in it."""
        return np.column_stack([xy, self.height(fitness) + 0.01 * self.width]).astype(np.float32)

    def camera(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """(position, look_at) of a camera in front of the box, a little above its relief."""
        (x0, x1), (y0, y1) = self.landscape.box
        centre = ((x0 + x1) / 2, (y0 + y1) / 2, HEIGHT * self.width / 3)
        return (centre[0], y0 - 0.9 * self.width, centre[2] + 0.8 * self.width), centre


def ring(centre: np.ndarray, sigma: float) -> np.ndarray:
    """Segments (RING_POINTS, 2, 3) of a circle of radius sigma around centre, at its height."""
    angles = np.linspace(0, 2 * np.pi, RING_POINTS + 1)
    points = np.column_stack([centre[0] + sigma * np.cos(angles), centre[1] + sigma * np.sin(angles),
                              np.full_like(angles, centre[2])]).astype(np.float32)
    return np.stack([points[:-1], points[1:]], axis=1)


class LandscapeView(View):
    """The scene and GUI of one 2-D landscape's runs, under the scene node ``/<name>``."""

    def __init__(self, server, landscape: Landscape, runs: list[tuple[str, RunRecord]]):
        self.relief = Relief(landscape)
        self.server, self.landscape = server, landscape
        self.root = f"/{landscape.name}"
        self.iterations = max(record.iterations for _, record in runs)
        self.width = self.relief.width
        self.iteration = 0
        self._lock = threading.RLock()  # re-entrant: setting the slider from here runs its callback here
        records = [record for _, record in runs]
        self.layers = [RunLayer(record.label + (f" seed {record.seed}" if self._seeds(records, record) else ""),
                                record, colour, trajectory(record))
                       for (_, record), colour in zip(runs, colours_for(records))]
        self.frame = server.scene.add_frame(self.root, show_axes=False)  # hides everything below it
        self._build_gui()
        self._draw_static()
        self.set_iteration(0)
        self.player = Player(self.playing, rate=lambda: float(self.speed.value), position=lambda: self.iteration,
                             last=lambda: self.iterations, move=self.set_iteration)

    @staticmethod
    def _seeds(records, record) -> bool:
        return sum(r.label == record.label for r in records) > 1

    def _draw_static(self) -> None:
        scene = self.server.scene
        self.surface = scene.add_mesh_trimesh(f"{self.root}/surface", self.relief.mesh())
        for index, layer in enumerate(self.layers):
            record = layer.record
            fitness = np.append(record.fitness, record.final_fitness)[: len(layer.path)]
            points = self.relief.lifted(layer.path, fitness)
            segments = np.stack([points[:-1], points[1:]], axis=1)
            name = f"{self.root}/runs/{index}"
            layer.handles["line"] = scene.add_line_segments(
                f"{name}/trajectory", segments, layer.colour, thickness=3.0, thickness_units="screen",
                visible=layer.visible)
            layer.handles["mean"] = scene.add_icosphere(
                f"{name}/mean", radius=0.015 * self.width, color=layer.colour, visible=layer.visible)
            layer.handles["ring"] = scene.add_line_segments(
                f"{name}/sigma", np.zeros((RING_POINTS, 2, 3), np.float32), layer.colour, thickness=1.5,
                thickness_units="screen", visible=layer.visible)
            layer.handles["population"] = scene.add_point_cloud(
                f"{name}/population", np.zeros((1, 3), np.float32), colors=layer.colour,
                point_size=0.012 * self.width, precision="float32", visible=False)

    # -- the timeline --------------------------------------------------------------------------

    def population_at(self, record: RunRecord, t: int):
        """(iteration, candidates (P, 2), fitness (P,)) of the kept population nearest at or
        before ``t``, or None when the record kept none."""
        if not record.has_population:
            return None
        kept = np.asarray(record.arrays["population_iterations"])
        index = int(np.searchsorted(kept, t, side="right")) - 1
        if index < 0:
            return None
        return int(kept[index]), record.arrays["population"][index], record.arrays["population_fitness"][index]

    def set_iteration(self, t: int) -> None:
        """Move every run's mean, ring and population to iteration ``t`` (clipped per run)."""
        with self._lock:
            self.iteration = int(np.clip(t, 0, self.iterations))
            for layer in self.layers:
                record, handles = layer.record, layer.handles
                step = min(self.iteration, len(layer.path) - 1)
                fitness = record.final_fitness if step >= record.iterations else float(record.fitness[step])
                centre = self.relief.lifted(layer.path[step][None], np.array([fitness]))[0]
                handles["mean"].position = tuple(float(c) for c in centre)
                handles["ring"].points = ring(centre, float(record.sigma[min(step, record.iterations - 1)]))
                population = self.population_at(record, step)
                cloud = handles["population"]
                if population is None:
                    cloud.visible = False
                else:
                    cloud.points = self.relief.lifted(population[1], population[2])
                    cloud.visible = layer.visible
            self._update_readout()
            if int(self.slider.value) != self.iteration:
                self.slider.value = self.iteration

    def _update_readout(self) -> None:
        """Per configuration (seeds shown): the medians over its seeds of the fitness at the mean
        and of the expected fitness at this iteration."""
        rows = [f"**iteration {self.iteration} / {self.iterations}**", "",
                "| configuration | seeds | fitness at the mean | expected fitness |", "|---|---:|---:|---:|"]
        groups: dict[str, list[tuple[float, float]]] = defaultdict(list)
        for layer in self.layers:
            if layer.visible:
                record = layer.record
                if self.iteration >= record.iterations:
                    pair = (record.final_fitness, record.final_expected_fitness)
                else:
                    pair = (float(record.fitness[self.iteration]), float(record.expected_fitness[self.iteration]))
                groups[record.label].append(pair)
        for label, pairs in groups.items():
            at_mean, expected = np.median(np.array(pairs), axis=0)
            rows.append(f"| {label} | {len(pairs)} | {at_mean:.4g} | {expected:.4g} |")
        self.readout.content = "\n".join(rows)

    def _build_gui(self) -> None:
        gui = self.server.gui
        self.folder = gui.add_folder(self.landscape.name)
        with self.folder:
            self.slider = gui.add_slider("iteration", min=0, max=self.iterations, step=1, initial_value=0)
            self.playing = gui.add_checkbox("play", initial_value=False)
            self.speed = gui.add_slider("iterations / s", min=1, max=500, step=1, initial_value=50)
            self.mode = gui.add_dropdown("surface", ("surface", "heatmap"), initial_value="surface")
            self.readout = gui.add_markdown("")
            with gui.add_folder("runs", expand_by_default=False):
                for layer in self.layers:
                    layer.toggle = gui.add_checkbox(layer.label, initial_value=True)
                    layer.toggle.on_update(lambda _event, layer=layer: self._show(layer))
        self.slider.on_update(lambda _event: self.set_iteration(int(self.slider.value))
                              if int(self.slider.value) != self.iteration else None)
        self.mode.on_update(lambda _event: self._set_mode(self.mode.value))

    def _show(self, layer: RunLayer) -> None:
        for name in ("line", "mean", "ring"):
            layer.handles[name].visible = layer.visible
        self.set_iteration(self.iteration)

    def _set_mode(self, mode: str) -> None:
        with self._lock:  # not while the player moves the handles being replaced
            self.relief.flat = mode == "heatmap"
            self._draw_static()
            self.set_iteration(self.iteration)

    def camera(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        return self.relief.camera()

"""The browser view of MuJoCo runs (viser): a run's final policy replayed, with K perturbed
copies of it side by side, so that what Lehman et al. (2018) show in their video can be seen:
perturb an ES policy and it keeps walking, perturb a GA policy and it falls. Or the copies are
the same policy in other worlds (``robustness.dynamics``): a heavier body, less friction, a
weaker motor, shoves, so that a policy's tolerance of a mismatched world can be watched too.

The bodies are drawn from the model's own geoms (spheres, capsules, cylinders, boxes,
ellipsoids; planes as a grid), each body a scene frame moved to the pose MuJoCo gave it at the
current step (``Landscape.rollout``). Copy 0 is the policy itself; copy k > 0 is the policy
plus sigma z_k, z_k ~ N(0, I) drawn from a fixed seed, sigma in parameter units; or, with
"copies differ in" set to the world, copy k is the policy itself in a world whose chosen factor
takes the k-th of K evenly spaced values from "from" to "to" (each factor's default range to
begin with). A time scrubber, play/pause, a playback speed (x real time), a run chooser, sigma,
the factor and its range, K, and a readout of each copy's return so far.
"""

from __future__ import annotations

import threading

import numpy as np

from sigmascope.landscapes.base import Landscape
from sigmascope.landscapes.mujoco.dynamics import FACTORS, World, with_factor
from sigmascope.optimizers.records import RunRecord
from sigmascope.viewer.player import Player, View

SPACING = 1.5  # m between copies, along y
PERTURBATION_SEED = 0
PARAMETERS, WORLD = "their parameters", "the world"  # what the copies differ in


def geom_meshes(model) -> list[tuple[int, object, np.ndarray, np.ndarray]]:
    """(body, trimesh, position, wxyz) of every drawable geom, poses relative to its body."""
    import mujoco
    import trimesh

    kinds = mujoco.mjtGeom
    out = []
    for g in range(model.ngeom):
        kind, size = model.geom_type[g], model.geom_size[g]
        if kind == kinds.mjGEOM_SPHERE:
            mesh = trimesh.creation.icosphere(subdivisions=2, radius=size[0])
        elif kind == kinds.mjGEOM_CAPSULE:  # along the geom's z, half-length size[1]
            mesh = trimesh.creation.capsule(height=2 * size[1], radius=size[0], count=[12, 12])
        elif kind == kinds.mjGEOM_CYLINDER:
            mesh = trimesh.creation.cylinder(radius=size[0], height=2 * size[1], sections=16)
        elif kind == kinds.mjGEOM_BOX:
            mesh = trimesh.creation.box(extents=2 * size)
        elif kind == kinds.mjGEOM_ELLIPSOID:
            mesh = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
            mesh.apply_scale(size)
        else:  # planes are the floor grid; height fields and meshes are not in these tasks
            continue
        rgba = np.clip(model.geom_rgba[g], 0, 1)
        mesh.visual.vertex_colors = np.tile((255 * rgba).astype(np.uint8), (len(mesh.vertices), 1))
        out.append((int(model.geom_bodyid[g]), mesh, model.geom_pos[g].copy(), model.geom_quat[g].copy()))
    return out


class MujocoView(View):
    """The scene and GUI of one MuJoCo landscape's runs, under the scene node ``/<name>``."""

    def __init__(self, server, landscape: Landscape, runs: list[tuple[str, RunRecord]], copies: int = 4,
                 sigma: float | None = None):
        if not landscape.replayable:
            raise ValueError(f"{landscape.name!r} has no episodes to replay")
        self.server, self.landscape, self.runs = server, landscape, runs
        self.root = f"/{landscape.name}"
        self.labels = [f"{record.label} seed {record.seed}" for _, record in runs]
        default_sigma = sigma if sigma is not None else float(runs[0][1].optimizer.get("sigma") or 0.02)
        self.step = 0
        self._lock = threading.RLock()  # re-entrant: setting a slider from here runs its callback here
        self._quiet = False  # while the view sets several controls itself: one replay after, not one each
        self.frame = server.scene.add_frame(self.root, show_axes=False)
        self._build_gui(copies, default_sigma)
        self.replay()
        # speed is in units of real time: steps per second = speed / dt
        self.player = Player(self.playing, rate=lambda: float(self.speed.value) / self.episodes[0]["dt"],
                             position=lambda: self.step, last=lambda: self.steps - 1, move=self.set_step)

    # -- episodes --------------------------------------------------------------------------

    def thetas(self) -> np.ndarray:
        """The chosen run's final mean and its perturbed copies, (K + 1, n)."""
        record = self.runs[self.labels.index(self.run_choice.value)][1]
        theta = np.asarray(record.final_mean, dtype=float)
        rng = np.random.default_rng(PERTURBATION_SEED)
        noise = rng.standard_normal((int(self.copies.value), theta.size))
        return np.vstack([theta, theta + float(self.sigma.value) * noise])

    def worlds(self) -> list[World]:
        """Each copy's world: the nominal one for the policy, and in world mode the chosen
        factor at K evenly spaced values of its range for copies 1..K."""
        count = int(self.copies.value)
        if self.differ.value != WORLD:
            return [World()] * (count + 1)
        name, low, high = self.factor.value, float(self.low.value), float(self.high.value)
        values = np.linspace(low, high, count) if count > 1 else np.array([high] * count)
        return [World(), *(with_factor(World(), name, max(0.0, v)) for v in values)]

    def replay(self) -> None:
        """Run the episodes of the current choice and rebuild the robots."""
        record = self.runs[self.labels.index(self.run_choice.value)][1]
        worlds = self.worlds()
        thetas = self.thetas() if self.differ.value != WORLD else [record.final_mean] * len(worlds)
        if self.differ.value == WORLD:
            name = self.factor.value
            self.copy_names = ["policy", *(f"{name} = {getattr(world, name):g}" for world in worlds[1:])]
        else:
            self.copy_names = ["policy", *(f"perturbed {k}" for k in range(1, len(worlds)))]
        try:
            episodes = [self.landscape.rollout(theta, seed=record.seed, world=None if world == World() else world)
                        for theta, world in zip(thetas, worlds)]
        except ValueError as error:  # a factor this task's model has nothing for: say so, keep what is shown
            self.readout.content = f"**{error}**"
            return
        with self._lock:
            self.episodes = episodes
            self.steps = max(len(e["xpos"]) for e in episodes)
            self.returns = [np.concatenate([[0.0], np.cumsum(e["reward"])]) for e in episodes]
            self._draw_robots()
            self.scrubber.max = self.steps - 1
            self.set_step(min(self.step, self.steps - 1))

    def _draw_robots(self) -> None:
        scene = self.server.scene
        for handle in getattr(self, "_robot_handles", []):
            handle.remove()
        self._robot_handles, self.bodies = [], []
        model = self.episodes[0]["model"]
        meshes = geom_meshes(model)
        scene.add_grid(f"{self.root}/floor", width=2 * SPACING * (len(self.episodes) + 1), height=4.0,
                       position=(0.0, SPACING * (len(self.episodes) - 1) / 2, 0.0))
        for copy, episode in enumerate(self.episodes):
            offset = np.array([0.0, SPACING * copy, 0.0])
            copy_root = scene.add_frame(f"{self.root}/copy{copy}", show_axes=False, position=tuple(offset))
            self._robot_handles.append(copy_root)
            frames = {}
            for body in sorted({b for b, *_ in meshes} - {0}):
                frames[body] = scene.add_frame(f"{self.root}/copy{copy}/{episode['body_names'][body]}", show_axes=False)
            for index, (body, mesh, position, wxyz) in enumerate(meshes):
                parent = f"{self.root}/copy{copy}/{episode['body_names'][body]}" if body else f"{self.root}/copy{copy}"
                scene.add_mesh_trimesh(f"{parent}/geom{index}", mesh, position=tuple(position), wxyz=tuple(wxyz))
            self.bodies.append(frames)

    # -- the timeline ------------------------------------------------------------------------

    def set_step(self, step: int) -> None:
        """Every copy's bodies at ``step`` (an episode that ended earlier holds its last pose)."""
        with self._lock:
            self.step = int(np.clip(step, 0, self.steps - 1))
            with self.server.atomic():
                for frames, episode in zip(self.bodies, self.episodes):
                    t = min(self.step, len(episode["xpos"]) - 1)
                    for body, frame in frames.items():
                        frame.position = tuple(float(v) for v in episode["xpos"][t, body])
                        frame.wxyz = tuple(float(v) for v in episode["xquat"][t, body])
            self._update_readout()
            if int(self.scrubber.value) != self.step:
                self.scrubber.value = self.step

    def _update_readout(self) -> None:
        dt = self.episodes[0]["dt"]
        rows = [f"**t = {self.step * dt:.2f} s** (step {self.step} / {self.steps - 1})", "",
                "| copy | return so far | episode |", "|---|---:|---:|"]
        for copy, (_episode, returns) in enumerate(zip(self.episodes, self.returns)):
            t = min(self.step, len(returns) - 1)
            state = ("ended" if self.step >= len(returns) - 1 and len(returns) < self.steps
                     else f"{len(returns) - 1} steps")
            rows.append(f"| {self.copy_names[copy]} | {returns[t]:.4g} | {state} |")
        self.readout.content = "\n".join(rows)

    def _build_gui(self, copies: int, sigma: float) -> None:
        gui = self.server.gui
        self.folder = gui.add_folder(self.landscape.name)
        with self.folder:
            self.run_choice = gui.add_dropdown("run", tuple(self.labels), initial_value=self.labels[0])
            self.sigma = gui.add_number("perturbation sigma", initial_value=sigma, min=0.0, step=1e-4)
            self.copies = gui.add_slider("perturbed copies", min=0, max=8, step=1, initial_value=copies)
            worlds = hasattr(self.landscape.task, "world_returns")  # tasks with a world to perturb
            self.differ = gui.add_dropdown("copies differ in", (PARAMETERS, WORLD) if worlds else (PARAMETERS,),
                                           initial_value=PARAMETERS)
            self.factor = gui.add_dropdown("world factor", tuple(FACTORS), initial_value="mass", disabled=not worlds)
            self.low = gui.add_number("from", initial_value=FACTORS["mass"].default_range[0], min=0.0, step=0.05)
            self.high = gui.add_number("to", initial_value=FACTORS["mass"].default_range[1], min=0.0, step=0.05)
            self.scrubber = gui.add_slider("step", min=0, max=1, step=1, initial_value=0)
            self.playing = gui.add_checkbox("play", initial_value=False)
            self.speed = gui.add_slider("speed (x real time)", min=0.1, max=4.0, step=0.1, initial_value=1.0)
            self.readout = gui.add_markdown("")
        self.scrubber.on_update(lambda _event: self.set_step(int(self.scrubber.value))
                                if int(self.scrubber.value) != self.step else None)
        for control in (self.run_choice, self.sigma, self.copies, self.differ, self.low, self.high):
            control.on_update(lambda _event: None if self._quiet else self.replay())
        self.factor.on_update(lambda _event: self._factor_chosen())

    def _factor_chosen(self) -> None:
        """A new factor starts at its default range (one replay, not one per number set)."""
        with self._lock:
            low, high = FACTORS[self.factor.value].default_range
            self._quiet = True
            try:
                self.low.value, self.high.value = float(low), float(high)
            finally:
                self._quiet = False
        self.replay()

    def camera(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """(position, look_at): the row of copies seen from the front and above."""
        middle = SPACING * (len(self.episodes) - 1) / 2
        return (3.0 + middle, middle - 0.5, 1.8), (0.0, middle, 0.8)

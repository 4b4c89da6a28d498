"""Run records as rerun recordings (.rrd): open them in the rerun viewer, or read them back
with ``rerun.chunk.RrdReader``.

What a recording holds, per run ``runs/<name>`` (``run_name``: the record's label and seed):

- on the ``iteration`` timeline, the scalars ``fitness`` (at the mean), ``expected_fitness``,
  ``sigma`` and ``evaluations``, and for a 2-D landscape the ``mean`` (a point) and the kept
  ``population`` (points), in parameter units;
- for a MuJoCo task, the final mean's episode: every body's pose as ``episode/<body>``
  (Transform3D, m) and the step's ``episode/reward``, on the ``sim_time`` timeline (s).

Each 2-D landscape's fitness is ``landscapes/<name>/fitness``: an image (viridis; row 0 the
box's top), logged once, static.

The file is written with no viewer and no server, whole or not at all: every run's landscape is
made first, and the recording is renamed to its name only when it is complete. ``connect`` also
streams to a rerun viewer already listening there (``rerun+http://127.0.0.1:9876/proxy``); the
viewer is never started for you, and rerun's web server (which listens on every interface)
never is.
"""

from __future__ import annotations

import re
import socket
from collections.abc import Sequence
from pathlib import Path
from urllib.parse import urlparse

import numpy as np

from sigmascope.landscapes.registry import for_record
from sigmascope.optimizers.records import RunRecord
from sigmascope.util.extras import require
from sigmascope.util.files import shared_mode, write_atomically_by_name

APPLICATION = "sigmascope"


class RerunError(ValueError):
    """A recording that cannot be made as asked (no viewer at the given address)."""


def run_name(record: RunRecord) -> str:
    """An entity-path part: the label and seed with anything but letters, digits, '.' and '-'
    as '_' ("openai-es_sigma_0.16_seed_3"; rerun would escape spaces)."""
    return re.sub(r"[^A-Za-z0-9.\-]+", "_", f"{record.label} seed {record.seed}")


def _viewer_listening(url: str) -> bool:
    """rerun's gRPC sink waits seconds for a viewer that is not there: ask the port first."""
    parsed = urlparse(url.replace("rerun+", "", 1))
    try:
        with socket.create_connection((parsed.hostname or "127.0.0.1", parsed.port or 9876), timeout=1):
            return True
    except OSError:
        return False


def write(runs: Sequence[RunRecord], path: str | Path, connect: str | None = None, episodes: bool = True,
          landscapes: Sequence | None = None) -> Path:
    """Record ``runs`` into the file ``path`` (and the viewer at ``connect``); returns the path.
    ``episodes``: replay each MuJoCo run's final mean (one episode each). ``landscapes``: each
    run's landscape, when the caller has made them (``for_record``), else made here.

    Every run's landscape is made before anything is written, so a record that cannot be
    recorded fails the call with no file; the recording goes to a temporary file in ``path``'s
    folder that is renamed to ``path`` only when it is whole (``files.write_atomically_by_name``):
    a failure or a Ctrl-C midway leaves no partial ``.rrd``."""
    require("rerun")
    path = Path(path)
    if connect and not _viewer_listening(connect):
        raise RerunError(f"no rerun viewer listens at {connect} (start one with `rerun`, or leave out the option)")
    landscapes = [for_record(record) for record in runs] if landscapes is None else list(landscapes)
    write_atomically_by_name(path, lambda temporary: _record(runs, landscapes, temporary, connect, episodes),
                             mode=shared_mode())
    return path


def _record(runs, landscapes, file: Path, connect: str | None, episodes: bool) -> None:
    """The recording into ``file`` (and the viewer at ``connect``)."""
    import rerun as rr

    stream = rr.RecordingStream(APPLICATION)
    sinks = [rr.FileSink(str(file))]
    if connect:
        sinks.append(rr.GrpcSink(connect))
    stream.set_sinks(*sinks)
    try:
        drawn: set[str] = set()
        names: dict[str, int] = {}
        for record, landscape in zip(runs, landscapes, strict=True):
            name = run_name(record)
            names[name] = names.get(name, 0) + 1
            if names[name] > 1:
                name = f"{name} ({names[name]})"
            if landscape.dimension == 2 and landscape.box is not None and landscape.name not in drawn:
                _log_landscape(stream, landscape)
                drawn.add(landscape.name)
            _log_run(stream, f"runs/{name}", record, two_d=landscape.dimension == 2)
            if episodes and landscape.replayable:
                _log_episode(stream, f"runs/{name}/episode", landscape.rollout(record.final_mean, seed=record.seed))
    finally:
        stream.flush()
        stream.disconnect()  # the file is complete and closed before it is renamed


def _log_landscape(stream, landscape) -> None:
    import rerun as rr
    from matplotlib import colormaps

    _, _, values = landscape.grid(200)
    finite = values[np.isfinite(values)]
    low, high = float(finite.min()), float(finite.max())
    shade = (np.nan_to_num(values, nan=low) - low) / (high - low if high > low else 1.0)
    image = (255 * np.asarray(colormaps["viridis"](shade))[..., :3]).astype(np.uint8)[::-1]  # row 0: the top
    stream.log(f"landscapes/{landscape.name}/fitness", rr.Image(image), static=True)


def _log_run(stream, entity: str, record: RunRecord, two_d: bool) -> None:
    import rerun as rr

    steps = record.iterations
    columns = {"fitness": record.fitness, "expected_fitness": record.expected_fitness, "sigma": record.sigma,
               "evaluations": record.evaluations}
    times = rr.TimeColumn("iteration", sequence=np.arange(steps))
    for key, values in columns.items():
        stream.send_columns(f"{entity}/{key}", indexes=[times],
                            columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=float)))
    if not two_d:
        return
    means = record.mean_trajectory
    kept = np.append(record.arrays.get("mean_iterations", np.arange(len(means) - 1)), steps)
    stream.send_columns(f"{entity}/mean", indexes=[rr.TimeColumn("iteration", sequence=kept)],
                        columns=rr.Points2D.columns(positions=means).partition([1] * len(means)))
    if record.has_population:
        population = np.asarray(record.population)
        stream.send_columns(
            f"{entity}/population",
            indexes=[rr.TimeColumn("iteration", sequence=np.asarray(record.population_iterations))],
            columns=rr.Points2D.columns(positions=population.reshape(-1, 2)).partition(
                [population.shape[1]] * len(population)))


def _log_episode(stream, entity: str, episode: dict) -> None:
    import rerun as rr

    steps = len(episode["xpos"])
    times = rr.TimeColumn("sim_time", duration=np.arange(steps) * episode["dt"])
    for index, body in enumerate(episode["body_names"]):
        if index == 0:
            continue  # the world does not move
        w, x, y, z = np.moveaxis(episode["xquat"][:, index], -1, 0)
        stream.send_columns(f"{entity}/{body}", indexes=[times], columns=rr.Transform3D.columns(
            translation=episode["xpos"][:, index], quaternion=np.stack([x, y, z, w], axis=1)))
    rewarded = rr.TimeColumn("sim_time", duration=np.arange(1, steps) * episode["dt"])
    stream.send_columns(f"{entity}/reward", indexes=[rewarded], columns=rr.Scalars.columns(scalars=episode["reward"]))

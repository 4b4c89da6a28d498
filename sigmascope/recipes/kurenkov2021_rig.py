"""Recipe: Kurenkov & Maksudov (2021)'s comparison (``kurenkov2021``: Guided-ES steered by the
JAX twin against vanilla ES and CMA-ES, 500 real episodes per run) on the emulated rig instead of
the MuJoCo pendulum: every episode goes through the serial protocol and the host driver, as it
would on a physical rig (``hardware.rig.RigTask``: damped to rest, then 500 steps at 100 Hz, the
cost from the measured angle and velocity).

The rig is the Python emulator, or with ``firmware`` the reference C firmware
(``hardware.firmware_emulator``), in lock-step (``EmulatorOptions(lockstep_ticks=10)``: its
clock moves one control period per command), and the driver runs as fast as the round trips go
(``Rig(speed=math.inf)``): an episode is what it would be in real time, in a few hundredths of
the time. The methods, hyperparameters, starts, threshold, summary and figure are
``kurenkov2021``'s; the runs are ``hardware train``'s (``hardware.train.train``: one episode
at a time, a checkpoint after each), so the mean is run every iteration and at the end only the
final mean (every episode the learning curve counts is run on the rig, and no other).

The report's robustness study perturbs each final policy 200 times; on a rig that would be 200
episodes per run, so it scores the policies on the MuJoCo pendulum instead
(``REPORT_LANDSCAPE``: the same rig model in simulation), which the report says.
"""

from __future__ import annotations

import math
import tempfile
from collections.abc import Sequence
from pathlib import Path

from sigmascope.recipes import kurenkov2021 as paper
from sigmascope.recipes.curves import Progress

NAME = "kurenkov2021-rig"
TITLE = "Kurenkov & Maksudov 2021 on the emulated rig (serial protocol, lock-step): Guided-ES by a JAX twin"
ITERATIONS = paper.ITERATIONS
DEFAULT_SEEDS = paper.DEFAULT_SEEDS[:5]  # episodes on the rig are dearer; 5 decide only the claim against vanilla ES
METHODS = paper.METHODS
REPORT = paper.REPORT
REPORT_LANDSCAPE = paper.LANDSCAPE  # where the report perturbs the final policies (module docstring)
RATE_HZ, STEPS = 100.0, 500  # the recipe's episodes: 5 s at 100 Hz
LINK_LOSSES = 3  # per run: a lost link (a write that timed out on a loaded machine) is resumed this often
DEVIATIONS = (*paper.DEVIATIONS,
              "the episodes run on the emulated rig through the serial protocol, in lock-step; the mean is run "
              "every iteration; the report's robustness study scores the policies on the MuJoCo pendulum")

configurations = paper.configurations
work_units = paper.work_units
write = paper.write


def run_all(seeds: Sequence[int] = DEFAULT_SEEDS, iterations: int = ITERATIONS, progress: Progress | None = None,
            firmware: bool = False, journal: Path | None = None):
    """Every method on every seed on one emulated rig, each within ``iterations`` real episodes;
    ``journal``: the driver's journal folder (default a temporary one)."""
    from sigmascope.hardware import rig as rig_task
    from sigmascope.hardware.driver import LinkLost, Rig
    from sigmascope.hardware.emulator import Emulator, EmulatorOptions, lockstep_ticks
    from sigmascope.hardware.firmware_emulator import FirmwareEmulator
    from sigmascope.hardware.train import train
    from sigmascope.landscapes.mujoco import pendulum
    from sigmascope.landscapes.mujoco.policy import Policy

    options = EmulatorOptions(lockstep_ticks=lockstep_ticks(RATE_HZ))
    scratch = Path(tempfile.mkdtemp(prefix="kurenkov2021-rig-"))  # the trainer's checkpoints and episode logs
    journal = journal or scratch / "journal"
    policy = Policy.mlp(2 * pendulum.HISTORY, pendulum.HIDDEN, 1, squash=True)  # the recipe's, tanh output
    results = []
    with (FirmwareEmulator if firmware else Emulator)(options) as emulator, \
            Rig(emulator.path, journal, speed=math.inf).session() as rig:
        rig.reset(rest_time=0.5)
        rig.zero()  # hanging at rest is the task's zero
        for method in METHODS:
            steps = max(1, iterations // method.episodes_per_iteration)
            for seed in seeds:
                if progress:
                    progress(f"{method.label}, seed {seed}: {steps} iterations on the rig", 0)
                task = rig_task.RigTask(rig, policy, steps=STEPS, rate_hz=RATE_HZ)
                landscape = rig_task.make(task, surrogate="gradient")
                losses = []
                while True:  # `hardware train`'s trainer: one episode at a time, checkpointed after each
                    try:
                        record = train(landscape, method.optimizer(), steps, scratch / f"{method.slug}_seed{seed}",
                                       seed=int(seed), start=paper.start(int(seed)))
                        break
                    except LinkLost as error:  # as on a bench: reconnect, and resume from the checkpoint
                        losses.append(str(error))
                        if len(losses) > LINK_LOSSES:
                            raise
                        if progress:
                            progress(f"{method.label}, seed {seed}: the link was lost; resuming", 0)
                        rig.reconnect()
                record.run.update({"recipe": NAME, "label": method.label, "slug": method.slug,
                                   "episodes_per_iteration": method.episodes_per_iteration, "budget": iterations,
                                   "rig_episodes_run": task.episodes, "link_losses": losses,
                                   "emulator": "firmware" if firmware else "python"})
                results.append((method, record))
                if progress:
                    progress("", 1)
    return results


def summarize(results) -> dict:
    summary = paper.summarize(results)
    summary.update(recipe=NAME, title=TITLE, deviations=list(DEVIATIONS),
                   rig_episodes_run={f"{record.run['slug']} seed {record.seed}": record.run["rig_episodes_run"]
                                     for _, record in results})
    return summary

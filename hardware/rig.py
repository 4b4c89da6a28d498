"""The rig as a landscape: the MuJoCo pendulum's swing-up task (``landscapes.mujoco.pendulum``:
the same policy, observations and cost) evaluated episode by episode on a rig through the driver.

One evaluation is one real episode: the arm is damped to rest (``Rig.reset``), then the policy
runs for ``steps`` control steps at ``rate_hz``. Each step it sees the last four (q, q') pairs,
newest first, where q = phi + 3 pi / 2 is the paper's frame and phi the encoder's angle from
its zero (hanging), less the whole turns the arm rests at when the episode starts (an episode
that spun it round leaves it hanging some turns away; every episode starts at phi = 0, as the
MuJoCo task's and the twin's do), and it outputs a current in (-1, 1) A (tanh-squashed), sent in mA. The cost
is sum over steps of (0.5 J phi'^2 - m g l cos phi)^2 in J^2, from the measured angle and
velocity, with the rig model's J, m, g and l. Fitness = -cost.

An episode the driver flags invalid (a missing sample, a lost frame, a refused command) is run
again, up to ``retries`` times: its cost would be of an episode that did not happen as
commanded. The surrogate is the JAX twin's (Kurenkov & Maksudov's Algorithm 2 by default).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sigmascope.hardware.driver import LATCHED_REASON, Refused, Rig, RigError
from sigmascope.landscapes.base import Landscape
from sigmascope.landscapes.mujoco import pendulum
from sigmascope.landscapes.mujoco.policy import Policy

NAME = "rig-pendulum"


@dataclass
class RigTask:
    rig: Rig  # connected and zeroed
    policy: Policy
    steps: int = 500
    rate_hz: float = 100.0
    retries: int = 2
    rest_time: float = 0.5  # s at rest before an episode starts
    model: pendulum.RigParameters = pendulum.RigParameters()
    episodes: int = 0  # run so far, repeats included

    def cost(self, theta: np.ndarray) -> float:
        """One valid episode's cost (J^2); ``RigError`` after ``retries`` invalid ones.

        A watchdog that tripped because this host stalled (the device refuses with "latched")
        is cleared, noted in the journal, and the episode run again: the stall was the host's,
        and the arm was stopped by the watchdog as it should be."""
        for _ in range(self.retries + 1):
            try:
                self.rig.reset(rest_time=self.rest_time)
                episode = self._episode(theta)
            except Refused as refusal:
                if refusal.reason != LATCHED_REASON:
                    raise
                self.rig.journal.note(event="watchdog latched; cleared", refused=refusal.kind)
                self.rig.clear()
                continue
            self.episodes += 1
            if episode.valid:
                cpr = self.rig.info.counts_per_rev
                phi, omega = episode.angles(cpr), episode.velocities(cpr)
                m = self.model
                return float(np.sum((0.5 * m.inertia * omega**2 - m.mgl * np.cos(phi)) ** 2))
            self.rig.journal.note(event="episode repeated", missing=episode.missing, aborted=episode.aborted)
        raise RigError(f"{self.retries + 1} episodes in a row were invalid (missing samples or a refused command): "
                       "check the rig and the line (sigmascope hardware check)")

    def _episode(self, theta: np.ndarray):
        unpacked = self.policy.unpack(np.asarray(theta, dtype=float)[None])
        history = np.zeros((1, 2 * pendulum.HISTORY))
        history[:, 0::2] = pendulum.OBSERVED_OFFSET  # hanging at rest
        cpr = self.rig.info.counts_per_rev
        scale = 2 * np.pi / cpr
        # The encoder counts turns: after an episode that spun the arm round, it rests hanging
        # k whole turns from the zero. The policy (and the twin, and MuJoCo) start each episode
        # at phi = 0, so each episode counts its angle from the whole turn it starts in.
        origin: list[int] = []

        def controller(state):
            if state is not None and state.kind == "STATE":
                if not origin:
                    origin.append(round(state["position"] / cpr) * cpr)
                history[:, 2:] = history[:, :-2].copy()
                history[0, 0] = (state["position"] - origin[0]) * scale + pendulum.OBSERVED_OFFSET
                history[0, 1] = state["velocity"] * scale
            current = float(self.policy.act(unpacked, history)[0, 0])  # A, tanh-squashed
            return 1000.0 * float(np.clip(current, -self.model.current_limit, self.model.current_limit))

        return self.rig.episode(controller, self.steps, self.rate_hz)


def make(task: RigTask, surrogate: str = "steps", simulator_rule=None,
         simulator_rule_name: str | None = None) -> Landscape:
    """The landscape of ``task``: fitness = -cost of one episode per parameter vector, run one
    after another; the surrogate is the JAX twin's gradient or 10 steps in it of
    ``simulator_rule`` (the run's update rule; default Adam at 1e-3), simulating the episode
    the rig runs (``task.steps`` steps at ``task.rate_hz``)."""
    import dataclasses

    import jax

    simulator = dataclasses.replace(pendulum.SURROGATE_DEFAULTS, steps=task.steps, dt=1.0 / task.rate_hz)
    if surrogate == "steps":
        def guide(theta, key=None):
            return pendulum.simulator_steps(theta, task.policy, simulator, rule=simulator_rule)
    elif surrogate == "gradient":
        def guide(theta, key=None):
            return -jax.grad(pendulum.surrogate_cost)(theta, task.policy, simulator)
    else:
        raise ValueError(f"surrogate must be 'steps' or 'gradient', got {surrogate!r}")

    def fitness(thetas, key=None):
        thetas = np.asarray(thetas, dtype=float)
        flat = thetas.reshape(-1, task.policy.size)
        return -np.array([task.cost(theta) for theta in flat]).reshape(thetas.shape[:-1])

    return Landscape(
        name=NAME,
        description=f"the pendulum swing-up on a rig ({task.rig.port}), one real episode per evaluation",
        dimension=task.policy.size,
        start=tuple(task.policy.initial(seed=0)),
        fitness_fn=fitness,
        deterministic=False,
        pure_jax=False,
        surrogate_gradient_fn=guide,
        tags=frozenset({"hardware", "paper:kurenkov2021"}),
        constants={"steps": task.steps, "rate_hz": task.rate_hz, "policy_sizes": list(task.policy.sizes),
                   "layers": task.policy.layers, "squash": task.policy.squash, "surrogate": surrogate,
                   "simulator_rule": simulator_rule_name or pendulum.DEFAULT_SIMULATOR_RULE, "cost_unit": "J^2"},
    )

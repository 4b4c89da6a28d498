"""Random hyperparameter search for the kurenkov2021 recipe, as Kurenkov & Maksudov picked
theirs (their hyperparams_search.py: 500-episode budget, 5 seeds, learning rate log-uniform in
[1e-4, 1], 1 to 12 pairs, Adam / SGD / Fromage, sigma log-uniform in [1e-3, 1], smooth output or
not, 0 to 40 simulator steps). Each trial runs one method on a few seeds of the recipe's task
and appends a JSON line: the hyperparameters, the episodes each seed needed to reach the
recipe's threshold (the budget if never) and the final costs.

    python benchmarks/kurenkov2021_search.py guided-es --trials 30 --out search.jsonl
    python benchmarks/kurenkov2021_search.py guided-es --stage focus --trials 16 --out search.jsonl
    python benchmarks/kurenkov2021_search.py --best search.jsonl
    python benchmarks/kurenkov2021_search.py --trial '{"method": "guided-es", "pairs": 1, "surrogate":
        "gradient", "hyperparameters": {...}}' --torque-constant 0.06499 --out ablation.jsonl

``--trial`` evaluates one given configuration by the same protocol; ``--torque-constant``
gives the simulator another torque constant than the recipe's (0.045 N m/A; the rig's is
0.06499), to measure what the sim-to-real gap costs.

Stages: ``broad`` (the paper's ranges), ``focus`` (narrowed around each method's best),
``wide-sigma`` for the two baselines, whose best sigmas lay at the top of the ranges first
searched, and ``cmean`` for CMA-ES's learning rate of the mean. A stage's trials depend only on
``--seed``, the method and the stage, so a stage can be run again after a change to the
algorithms (Guided-ES's focus stage was, when Fromage became per layer); ``--tag`` labels such
a rerun in the file. benchmarks/RESULTS.md says how many trials each method had in each stage.

Scaled to this machine: 3 seeds per trial (the paper's 5 are the recipe's), the policy's
output squashed (the recipe's one task for all methods), Guided-ES's surrogate either the raw
simulator gradient (Algorithm 1) or 10 simulator steps (Algorithm 2), alpha in {0.1, 0.25, 0.5}
and k in {1, 2, 4} (the paper fixed 0.5 and 4). Vanilla ES is OpenAI-ES with per-coordinate
sigma in [1e-4, 0.1] and centred ranks or raw costs; CMA-ES searches sigma, the population and
(stage ``cmean``) the learning rate of its mean.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np

from sigmascope.landscapes.mujoco import pendulum
from sigmascope.optimizers import OptimizerError, run
from sigmascope.recipes import kurenkov2021

SEEDS = (100, 101, 102)  # not the recipe's seeds: hyperparameters are not chosen on the runs reported
METHODS = ("guided-es", "vanilla-es", "cma-es")
STAGES = ("broad", "focus", "wide-sigma", "cmean")


def sample(method: str, rng: np.random.Generator, stage: str = "broad") -> dict:
    def log_uniform(low, high):
        return float(np.exp(rng.uniform(np.log(low), np.log(high))))

    if stage == "focus":
        return sample_near_the_best(method, rng, log_uniform)
    if stage == "wide-sigma":
        return sample_wide_sigma(method, rng, log_uniform)
    if stage == "cmean":
        return sample_cmean(method, rng, log_uniform)
    trial = {"method": method, "pairs": int(rng.integers(1, 13))}
    if method == "cma-es":
        trial["hyperparameters"] = {"sigma": log_uniform(1e-3, 1.0)}
    elif method == "vanilla-es":
        trial["hyperparameters"] = {"sigma": log_uniform(1e-4, 0.1), "lr": log_uniform(1e-4, 1.0),
                                    "update": str(rng.choice(["adam", "sgd", "fromage"])),
                                    "shaping": str(rng.choice(["centered_ranks", "none"]))}
    else:
        trial["hyperparameters"] = {"sigma": log_uniform(1e-3, 1.0), "lr": log_uniform(1e-4, 1.0),
                                    "update": str(rng.choice(["adam", "sgd", "fromage"])),
                                    "alpha": float(rng.choice([0.1, 0.25, 0.5])), "k": int(rng.choice([1, 2, 4]))}
        trial["surrogate"] = str(rng.choice(["gradient", "steps"]))
    return trial


def sample_near_the_best(method: str, rng: np.random.Generator, log_uniform) -> dict:
    """The second stage: each method's ranges narrowed around its best trials of the broad
    stage (benchmarks/RESULTS.md lists both stages): the same number of trials per method."""
    trial = {"method": method, "pairs": int(rng.integers(1, 7))}
    if method == "cma-es":
        trial.update(pairs=int(rng.integers(2, 13)), hyperparameters={"sigma": log_uniform(0.005, 0.05)})
    elif method == "vanilla-es":
        trial["hyperparameters"] = {"sigma": log_uniform(0.005, 0.1), "lr": log_uniform(0.01, 0.1),
                                    "update": str(rng.choice(["adam", "fromage"])), "shaping": "centered_ranks"}
    else:
        trial["hyperparameters"] = {"sigma": log_uniform(1e-3, 3e-2), "lr": log_uniform(0.01, 0.1),
                                    "update": "fromage", "alpha": float(rng.choice([0.1, 0.25])),
                                    "k": int(rng.choice([1, 2]))}
        trial["surrogate"] = str(rng.choice(["gradient", "steps"]))
    return trial


def sample_wide_sigma(method: str, rng: np.random.Generator, log_uniform) -> dict:
    """A third stage for the baselines, after their best sigmas came out at the top of the
    ranges searched (vanilla ES's broad range stopped at 0.1; CMA-ES's focused one at 0.05
    while its broad trials did best near 1): the paper's sigma range [1e-3, 1] (to 2 for
    CMA-ES, whose sigma is only its start), the rest as in the focused stage."""
    if method == "cma-es":
        return {"method": method, "pairs": int(rng.integers(1, 7)), "hyperparameters": {"sigma": log_uniform(0.1, 2.0)}}
    if method == "vanilla-es":
        return {"method": method, "pairs": int(rng.integers(1, 7)),
                "hyperparameters": {"sigma": log_uniform(0.03, 1.0), "lr": log_uniform(0.01, 0.1),
                                    "update": str(rng.choice(["adam", "fromage"])), "shaping": "centered_ranks"}}
    raise SystemExit("the wide-sigma stage is for the baselines (Guided-ES's best sigma lay inside its range)")


def sample_cmean(method: str, rng: np.random.Generator, log_uniform) -> dict:
    """A stage for CMA-ES's learning rate of the mean (pycma's CMA_cmean), which Kurenkov &
    Maksudov set to their run's learning rate, log-uniform in [1e-4, 1]; sigma and the
    population as in the wide-sigma stage, where CMA-ES's best lay."""
    if method != "cma-es":
        raise SystemExit("the cmean stage is CMA-ES's (the others have a learning rate of their own)")
    return {"method": method, "pairs": int(rng.integers(2, 7)),
            "hyperparameters": {"sigma": log_uniform(0.1, 2.0), "cmean": log_uniform(1e-4, 1.0)}}


def evaluate(trial: dict, seeds=SEEDS, torque_constant: float | None = None) -> dict:
    method = kurenkov2021.Method(trial["method"], trial["method"], trial["pairs"], trial["hyperparameters"])
    # Only Guided-ES asks for a surrogate; its Algorithm 2 steps take the trial's own rule and
    # learning rate, as in the paper's code.
    surrogate = trial.get("surrogate", "gradient")
    simulator = None
    if torque_constant is not None:
        simulator = dataclasses.replace(pendulum.SURROGATE_DEFAULTS, torque_constant=torque_constant)
        trial = {**trial, "simulator_torque_constant": torque_constant}
    task = method.task(surrogate, simulator)
    steps = kurenkov2021.ITERATIONS // method.episodes_per_iteration
    level, hits, finals, began = kurenkov2021.threshold(), [], [], time.perf_counter()
    for seed in seeds:
        try:
            record = run(method.optimizer(), task, steps, seed=seed, start=kurenkov2021.start(seed), mean_every=steps)
        except OptimizerError as error:  # a setting the optimizer refuses (pycma at population 2): a failed trial
            return {**trial, "seeds": list(seeds), "error": str(error), "episodes_to_threshold": [],
                    "final_costs": [], "median_episodes": float(kurenkov2021.ITERATIONS),
                    "median_final_cost": float("inf"), "seconds": time.perf_counter() - began}
        record.run.update({"episodes_per_iteration": method.episodes_per_iteration,
                           "budget": kurenkov2021.ITERATIONS})
        hits.append(kurenkov2021.episodes_to(record, level))
        finals.append(-record.final_fitness)
    return {**trial, "seeds": list(seeds), "episodes_to_threshold": hits, "final_costs": finals,
            "median_episodes": float(np.median(hits)), "median_final_cost": float(np.median(finals)),
            "seconds": time.perf_counter() - began}


def best(path: Path, count: int = 3) -> None:
    rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    for method in METHODS:
        ranked = sorted((r for r in rows if r["method"] == method),
                        key=lambda r: (r["median_episodes"], r["median_final_cost"]))
        for row in ranked[:count]:
            print(method, row["median_episodes"], row["episodes_to_threshold"],
                  [round(c, 2) for c in row["final_costs"]], row["pairs"], row.get("surrogate", ""),
                  row["hyperparameters"])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("method", nargs="?", choices=METHODS)
    parser.add_argument("--trials", type=int, default=30)
    parser.add_argument("--seed", type=int, default=0, help="of the search's own sampling")
    parser.add_argument("--stage", choices=STAGES, default="broad",
                        help="broad: the paper's ranges; focus: narrowed around the broad stage's best; "
                             "wide-sigma: the baselines' sigma up to the paper's 1")
    parser.add_argument("--out", type=Path, default=Path("kurenkov2021-search.jsonl"))
    parser.add_argument("--best", type=Path, help="print the best trials of a search file and stop")
    parser.add_argument("--trial", type=json.loads, help="evaluate this one configuration (JSON) instead")
    parser.add_argument("--torque-constant", type=float, help="the simulator's (N m/A; default the recipe's)")
    parser.add_argument("--tag", help="a label stored with every trial (a rerun of a stage after a change)")
    args = parser.parse_args(argv)
    if args.best:
        best(args.best)
        return 0
    if args.trial:
        with args.out.open("a") as out:
            out.write(json.dumps(evaluate(args.trial, torque_constant=args.torque_constant)) + "\n")
        return 0
    if args.method is None:
        parser.error("name a method, or --best FILE")
    rng = np.random.default_rng([args.seed, METHODS.index(args.method), STAGES.index(args.stage)])
    with args.out.open("a") as out:
        for _ in range(args.trials):
            trial = {**sample(args.method, rng, args.stage), "stage": args.stage}
            if args.tag:
                trial["tag"] = args.tag
            out.write(json.dumps(evaluate(trial, torque_constant=args.torque_constant)) + "\n")
            out.flush()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

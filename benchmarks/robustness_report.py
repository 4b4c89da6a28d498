"""Benchmark: a perturbation study on a 2-D landscape, and report generation for 200 runs.

    .venv/bin/python benchmarks/robustness_report.py [--repeats N] [--quick]

Two targets from the robustness issue, each timed in its own fresh process, ``--repeats`` times,
medians reported:

1. **A 1000-perturbation study on a 2-D landscape, warm** (target: well under 0.1 s).
   ``robustness.perturbation_study(donut, theta, 0.05, 1000)`` plus ``robustness.score``, after
   one warm-up call that compiles it; the median of 50 warm calls. Its peer is the same study
   as a plain vectorized numpy computation (the same formula, ``landscapes.synthetic.FORMULAS``
   with ``xp=numpy``, numpy's own normals), timed the same way in the same process, and the
   ratio is printed.
2. **Report generation for 200 runs of 1000 iterations** (target: under 10 s and under
   20 MB). The runs are OpenAI-ES on the donut: 4 sigmas x 50 seeds, every 50th population
   kept, as the lehman2018 recipe keeps them; made by one ``run_fused`` call and saved as
   records before the clock starts. Timed: what ``sigmascope report DIR --out report.html``
   does, in process: load the 200 records, ``robustness.report.build`` (200 studies of 1000
   perturbations plus the 5-sigma sweep, fresh expected fitness, every figure) and
   ``robustness.report.write``. Compilation is included (JAX's persistent cache is off). The
   file size of the HTML is printed, and so are the sizes of the embedded plotly.js and the
   JSON sidecar.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

from harness import peak_rss_mib, run_worker, start_jax, take_turns

STARTED = time.perf_counter()
PARTS = ("study", "report")
TARGETS = {"study_seconds": 0.1, "report_seconds": 10.0, "report_mb": 20.0}


def work_study(runs, iterations):
    start_jax(x64=True)
    import numpy as np

    from sigmascope import landscapes, robustness
    from sigmascope.landscapes import synthetic

    donut = landscapes.get("donut")
    theta = np.array([0.3, 0.05])
    began = time.perf_counter()
    robustness.score(robustness.perturbation_study(donut, theta, 0.05, 1000))  # compiles
    first = time.perf_counter() - began
    ours = []
    for _ in range(50):
        began = time.perf_counter()
        result = robustness.score(robustness.perturbation_study(donut, theta, 0.05, 1000))
        ours.append(time.perf_counter() - began)

    formula = synthetic.FORMULAS["donut"]
    rng = np.random.default_rng(0)
    plain = []
    for _ in range(50):
        began = time.perf_counter()
        values = formula(theta + 0.05 * rng.standard_normal((1000, 2)), xp=np)
        unperturbed = float(formula(theta[None], xp=np)[0])
        numpy_score = float(np.median(values)) / unperturbed
        np.quantile(values, [0.05, 0.25, 0.5, 0.75, 0.95])
        plain.append(time.perf_counter() - began)
    return {"seconds": sum(ours), "first": first, "warm": statistics.median(ours), "numpy": statistics.median(plain),
            "score": result.score, "numpy_score": numpy_score, "peak": peak_rss_mib()}


def work_report(runs, iterations):
    start_jax(x64=True)
    import numpy as np

    from sigmascope import landscapes
    from sigmascope.optimizers import OpenES, RunRecord, find_records, run_fused
    from sigmascope.robustness import report

    donut = landscapes.get("donut")
    sigmas = [0.16, 0.08, 0.04, 0.02]
    per_sigma = runs // len(sigmas)
    records = run_fused(OpenES(sigma=0.1, learning_rate=0.005, update="adam", shaping="none", population_size=100),
                        donut, iterations, seeds=list(range(per_sigma)) * len(sigmas),
                        sigma=np.repeat(sigmas, per_sigma).tolist(), population_every=50, dtype="float32")
    with tempfile.TemporaryDirectory() as folder:
        for k, record in enumerate(records):
            record.save(Path(folder) / "runs" / f"run{k:03d}")
        began = time.perf_counter()
        loaded = [(str(p), RunRecord.load(p)) for p in find_records([Path(folder) / "runs"])]
        built = report.build(loaded, sigma=0.05)
        written = report.write(built, Path(folder) / "report.html")
        seconds = time.perf_counter() - began
        from plotly.offline import get_plotlyjs

        return {"seconds": seconds, "runs": len(loaded), "iterations": iterations, "bytes": written["bytes"],
                "plotly_bytes": len(get_plotlyjs().encode()), "json_bytes": written["json"].stat().st_size,
                "figures": len(built.figures), "peak": peak_rss_mib()}


WORKERS = {"study": work_study, "report": work_report}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=3, help="fresh processes per part (default 3)")
    parser.add_argument("--quick", action="store_true", help="40 runs of 200 iterations, to try it out")
    parser.add_argument("--worker", choices=PARTS, help=argparse.SUPPRESS)
    parser.add_argument("--runs", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--iterations", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker:
        print(json.dumps(WORKERS[args.worker](args.runs, args.iterations)))
        return

    runs, iterations = (40, 200) if args.quick else (200, 1000)
    results = take_turns(PARTS, args.repeats,
                         lambda part: run_worker(__file__, part, "--runs", str(runs), "--iterations", str(iterations)))

    def med(part, key):
        return statistics.median(r[key] for r in results[part])

    warm, plain = med("study", "warm"), med("study", "numpy")
    print(f"\n1000-perturbation study on the donut (medians of {args.repeats} processes x 50 warm calls):")
    print(f"  sigmascope, warm      {1e3 * warm:8.2f} ms   (target < {1e3 * TARGETS['study_seconds']:g} ms: "
          f"{'met' if warm < TARGETS['study_seconds'] else 'NOT met'})")
    print(f"  sigmascope, first call (compiles) {med('study', 'first'):.2f} s")
    print(f"  plain numpy           {1e3 * plain:8.2f} ms   ratio numpy / sigmascope {plain / warm:.2f}x")
    print(f"  scores agree: sigmascope {results['study'][0]['score']:.4f}, "
          f"numpy {results['study'][0]['numpy_score']:.4f} (different normals: equal within sampling error)")
    seconds, megabytes = med("report", "seconds"), med("report", "bytes") / 1e6
    one = results["report"][0]
    print(f"\nreport of {one['runs']} runs x {one['iterations']} iterations, {one['figures']} figures "
          f"(median of {args.repeats} processes, compilation included):")
    each = ", ".join(f"{r['seconds']:.2f}" for r in results["report"])
    print(f"  time {seconds:.2f} s (each: {each})"
          f"   target < {TARGETS['report_seconds']:g} s: {'met' if seconds < TARGETS['report_seconds'] else 'NOT met'}")
    print(f"  HTML {megabytes:.2f} MB, of which plotly.js {one['plotly_bytes'] / 1e6:.2f} MB; JSON sidecar "
          f"{one['json_bytes'] / 1e6:.2f} MB   target < {TARGETS['report_mb']:g} MB: "
          f"{'met' if megabytes < TARGETS['report_mb'] else 'NOT met'}")
    print(f"  peak RSS {med('report', 'peak'):.0f} MiB (records made in the same process, before the clock)")
    failed = (warm >= TARGETS["study_seconds"] or seconds >= TARGETS["report_seconds"]
              or megabytes >= TARGETS["report_mb"])
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()

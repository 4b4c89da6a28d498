"""The whole study from Python (``robustness.study``, ``robustness.report``) against the command
line: the same records give, bit for bit, what ``sigmascope robustness --json`` prints and what
``sigmascope report`` writes, each command run in a process of its own; records may be given as
objects, paths or folders; bad input is one clear error; and the five lines of docs/extending.md's
"The whole study from Python" make records and a report with no environment variable set."""

import json
import os
import re
import subprocess
import sys

import numpy as np
import pytest

from sigmascope import cli, landscapes, optimizers, robustness
from sigmascope.optimizers import RecordError, RunRecord, find_records
from sigmascope.robustness import ReportError, RobustnessError


def _sigmascope(*argv: str, cwd=None) -> str:
    """``sigmascope ARGV`` in a fresh process (the command line's own x64 and defaults): its stdout."""
    done = subprocess.run([sys.executable, "-m", "sigmascope", *argv], capture_output=True, text=True, timeout=600,
                          stdin=subprocess.DEVNULL, check=False, cwd=cwd)
    assert done.returncode == 0, done.stderr
    return done.stdout


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Three methods on two landscapes, saved as record files: ES and finite differences on the
    donut (fitness > 0: Lehman's baseline) and ES on least squares (a cost: the report's rule
    takes the start)."""
    folder = tmp_path_factory.mktemp("runs")
    made = []
    for name, optimizer, seeds in [("donut", optimizers.OpenES(sigma=0.05, learning_rate=0.01), range(3)),
                                   ("donut", optimizers.FiniteDifference(learning_rate=0.01), range(2)),
                                   ("least-squares", optimizers.OpenES(sigma=0.01, learning_rate=0.002), range(2))]:
        out = folder / f"{name}-{optimizer.name}"
        for seed, record in zip(seeds, optimizers.run_fused(optimizer, landscapes.get(name), 12, seeds=seeds)):
            record.save(out / f"seed-{seed}.run.npz")
        made.append(str(out))
    return made


def test_a_study_from_python_is_the_command_lines_bit_for_bit(runs, tmp_path):
    text = _sigmascope("robustness", *runs, "--sigma", "0.05", "--perturbations", "40", "--out",
                       str(tmp_path / "robustness.json"))
    printed = json.loads((tmp_path / "robustness.json").read_text())
    result = robustness.study(runs, sigma=0.05, perturbations=40)
    assert json.loads(result.to_json()) == printed  # every float as the command wrote it: equal bits
    assert len(printed["runs"]) == 7 and {row["label"] for row in printed["methods"]} == {
        "openai-es sigma 0.05", "finite-difference", "openai-es sigma 0.01"}
    # Each landscape's own baseline, as the report takes it: Lehman's on the donut, the start on the cost.
    starts = {str(path): float(RunRecord.load(path).fitness[0]) for path in find_records(runs[2:])}
    assert [e["baseline"] for e in printed["runs"]] == [0.0] * 5 + [starts[e["file"]] for e in printed["runs"][5:]]
    # The text too: what the command prints is the result's str().
    assert text == f"{result}; wrote {tmp_path / 'robustness.json'}\n"
    assert repr(result) == str(result) and "Mann-Whitney p" in str(result)


def test_records_as_objects_paths_or_folders_score_alike(runs):
    files = [str(path) for path in find_records(runs[:1])]
    by_folder = robustness.study(runs[0], sigma=0.05, perturbations=30)
    by_files = robustness.study(files, sigma=0.05, perturbations=30)
    by_objects = robustness.study([RunRecord.load(path) for path in files], sigma=0.05, perturbations=30)
    assert by_folder.data == by_files.data
    assert [entry["file"] for entry in by_objects.runs] == ["records[0]", "records[1]", "records[2]"]
    without_file = [[{k: v for k, v in entry.items() if k != "file"} for entry in r.runs] for r in (by_files,
                                                                                                    by_objects)]
    assert without_file[0] == without_file[1]
    assert by_objects.scores == by_files.scores and all(s is not None for s in by_objects.scores)
    one = robustness.study(RunRecord.load(files[0]), sigma=0.05, perturbations=30)
    assert one.data == one.runs[0] and one.runs[0]["score"] == by_objects.runs[0]["score"]


def test_a_report_from_python_is_the_command_lines(runs, tmp_path):
    (tmp_path / "cli").mkdir()
    _sigmascope("report", *runs, "--out", str(tmp_path / "cli" / "report.html"), "--perturbations", "30")
    written = robustness.report(runs, tmp_path / "api" / "report.html", perturbations=30)
    ours, theirs = (json.loads((tmp_path / side / "report.json").read_text()) for side in ("api", "cli"))
    assert ours == theirs and ours["settings"]["sigma"] == robustness.api.SIGMA
    assert written.html == tmp_path / "api" / "report.html" and "most robust" in repr(written)

    def page(side):  # the same page but for the minute it was written in
        return re.sub(r"written by sigmascope on [0-9: -]+;", "", (tmp_path / side / "report.html").read_text())

    assert page("api") == page("cli")
    assert written.report.summary == ours["summary"]


def test_a_policy_you_already_have_is_scored_as_theta_is(runs, tmp_path, capsys):
    donut = landscapes.get("donut")
    np.save(tmp_path / "mine.npy", np.array([0.31, -0.02]))
    capsys.readouterr()
    assert cli.main(["robustness", "--landscape", "donut", "--theta", str(tmp_path / "mine.npy"), "--sigma", "0.05",
                     "--perturbations", "30", "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    point = robustness.point(donut, tmp_path / "mine.npy")
    assert point.label == "mine" and point.final_fitness == pytest.approx(donut.fitness([[0.31, -0.02]])[0])
    ours = robustness.study([(str(tmp_path / "mine.npy"), point)], sigma=0.05, perturbations=30).data
    assert ours == printed
    with pytest.raises(optimizers.OptimizerError, match="takes 2 parameters"):
        robustness.point(donut, np.zeros(3))


def test_bad_input_is_one_clear_error(runs, tmp_path):
    (tmp_path / "empty").mkdir()
    (tmp_path / "junk.run.npz").write_bytes(b"not a zip")
    cases = [
        (RobustnessError, "records must be|give run records", lambda: robustness.study(42, sigma=0.05)),
        (RobustnessError, "records\\[1\\] is a dict", lambda: robustness.study([runs[0], {}], sigma=0.05)),
        (RobustnessError, "does not exist", lambda: robustness.study(tmp_path / "nothing", sigma=0.05)),
        (RobustnessError, "no run records", lambda: robustness.study(tmp_path / "empty", sigma=0.05)),
        (RobustnessError, "no run records", lambda: robustness.study([], sigma=0.05)),
        (RecordError, "junk.run.npz", lambda: robustness.study(tmp_path / "junk.run.npz", sigma=0.05)),
        (RobustnessError, "give sigma= .* or dynamics=", lambda: robustness.study(runs)),
        (RobustnessError, "one study at a time", lambda: robustness.study(runs, sigma=0.1, dynamics="mass")),
        (RobustnessError, "sigma must be a number > 0", lambda: robustness.study(runs, sigma=-1.0)),
        (RobustnessError, "sigma must be a number > 0", lambda: robustness.study(runs, sigma=float("nan"))),
        (RobustnessError, "perturbations must be an integer >= 1",
         lambda: robustness.study(runs, sigma=0.1, perturbations=0)),
        (RobustnessError, "baseline must be", lambda: robustness.study(runs, sigma=0.1, baseline="median")),
        (RobustnessError, "dynamics: ", lambda: robustness.study(runs, dynamics="mass=2:1")),
        (ReportError, "must be an .html file", lambda: robustness.report(runs, tmp_path / "report.txt")),
        (ReportError, "must be an .html file", lambda: robustness.report(runs, tmp_path)),
        (RobustnessError, "sigma must be a number > 0", lambda: robustness.report(runs, tmp_path / "r.html",
                                                                                 sigma=0.0)),
    ]
    for kind, message, call in cases:
        with pytest.raises(kind, match=message) as error:
            call()
        assert "\n" not in str(error.value)  # one line, as the command line prints it
    assert not list(tmp_path.glob("*.html")) and not (tmp_path / "r.json").exists()  # refused before any work


def test_the_defaults_are_the_command_lines():
    """The parser declares its defaults without importing JAX; these are the API's, the same."""
    api = robustness.api
    for command in ("robustness", "report"):
        args = cli.build_parser(command).parse_args([command, "records"] + (["--out", "r.html"] if command == "report"
                                                                           else []))
        assert (args.perturbations, args.repeats, args.seed, args.points, args.episodes) == (
            api.PERTURBATIONS, api.REPEATS, api.SEED, api.POINTS, api.EPISODES)
        assert args.baseline is None and args.per_layer is False  # None: the "auto" rule of BASELINE
    helped = _sigmascope("report", "--help")
    assert f"(default {api.SIGMA:g})" in helped and f"(default {api.PERTURBATIONS})" in helped


FIVE_LINES = """
import jax.numpy as jnp
from sigmascope import landscapes, optimizers, robustness

def my_loss(x):
    return jnp.sum((x - 0.5) ** 2, axis=-1)

task = landscapes.from_function(my_loss, dimension=4, maximize=False)
records = [optimizers.run(optimizers.OpenES(sigma=0.1, learning_rate=0.05), task, iterations=15, seed=s)
           for s in range(3)]
print(robustness.study(records, sigma=0.05, perturbations=50))
robustness.report(records, "report.html", perturbations=50)
"""


def test_the_five_line_study_runs_with_no_environment_variable_set(tmp_path):
    """A script's own function (``__main__``, importable by nobody else): its records are studied
    and reported in the process that made them. Without x64 the study says it is float32's."""
    (tmp_path / "study.py").write_text(FIVE_LINES)
    environment = {k: v for k, v in os.environ.items() if not k.startswith(("JAX_", "SIGMASCOPE_", "XLA_"))}
    done = subprocess.run([sys.executable, "study.py"], cwd=tmp_path, capture_output=True, text=True, timeout=600,
                          stdin=subprocess.DEVNULL, check=False, env=environment)
    assert done.returncode == 0, done.stderr
    assert "records[2]\n  openai-es sigma 0.1 seed 2 on my_loss: score" in done.stdout
    assert "PrecisionWarning" in done.stderr  # x64 off: not the command line's numbers, and it says so
    sidecar = json.loads((tmp_path / "report.json").read_text())
    assert len(sidecar["runs"]) == 3 and (tmp_path / "report.html").stat().st_size > 100_000

"""What ``sigmascope robustness`` prints for people, and which baseline it scores against: the
report's rule, so that the two commands give the same scores for the same runs."""

import json

from sigmascope import cli


def _runs(tmp_path, landscape, optimizer, seeds="0-2", **flags):
    out = tmp_path / f"{landscape}-{optimizer}"
    extra = [item for name, value in flags.items() for item in (f"--{name.replace('_', '-')}", str(value))]
    assert cli.main(["run", "--landscape", landscape, "--optimizer", optimizer, "--iterations", "15",
                     "--seeds", seeds, "--out", str(out), *extra]) == 0
    return out


def test_on_a_cost_landscape_robustness_scores_against_the_start_as_the_report_does(tmp_path, capsys):
    """least-squares' fitness is -loss, never positive: against 0 every score would be
    undefined; without --baseline the command takes the report's rule (the start)."""
    es = _runs(tmp_path, "least-squares", "openai-es", sigma=0.01, learning_rate=0.002)
    capsys.readouterr()
    assert cli.main(["robustness", str(es), "--sigma", "0.001", "--perturbations", "20", "--json"]) == 0
    entries = json.loads(capsys.readouterr().out)["runs"]
    assert all(entry["score"] is not None for entry in entries)
    assert cli.main(["robustness", str(es), "--sigma", "0.001", "--perturbations", "20", "--baseline", "zero",
                     "--json"]) == 0
    assert all(entry["score"] is None for entry in json.loads(capsys.readouterr().out)["runs"])
    # The report's rule gives the same baseline: the start.
    from sigmascope.optimizers import RunRecord, find_records
    from sigmascope.robustness.report_model import choose_baseline

    records = [RunRecord.load(path) for path in find_records([es])]
    assert choose_baseline("auto", records) == "start"


def test_several_methods_print_their_comparison(tmp_path, capsys):
    es = _runs(tmp_path, "donut", "openai-es", sigma=0.05, learning_rate=0.005)
    fd = _runs(tmp_path, "donut", "finite-difference")
    capsys.readouterr()
    assert cli.main(["robustness", str(es), str(fd), "--sigma", "0.05", "--perturbations", "30"]) == 0
    text = capsys.readouterr().out
    assert "methods (median robustness score" in text
    assert "openai-es sigma 0.05 - finite-difference on donut: median difference" in text
    assert "95 % CI" in text and "Mann-Whitney p" in text

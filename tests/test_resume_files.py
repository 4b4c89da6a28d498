"""run.json from someone else (a shared folder): ``run --resume DIR`` reads it within bounds and
checks each value as its flag would have been checked, so a crafted file is one line naming
run.json and exit 2 (the security review's r1-r10), never a traceback or a 99 TB allocation; and
no run asks for more than ``POPULATION_CAP`` candidates per iteration, from a flag or a file."""

import json

import pytest

from sigmascope import cli
from sigmascope.commands.hyperparameters import POPULATION_CAP
from sigmascope.commands.run_common import run_arguments
from tests import cli_checks

TINY = ["run", "--landscape", "donut", "--optimizer", "es", "--sigma", "0.1", "--iterations", "5"]


def run_file(folder, text: str | None = None, **changes):
    """``folder`` with the run.json of the tiny run, its values changed by ``changes`` (or ``text``)."""
    folder.mkdir(parents=True, exist_ok=True)
    if text is None:
        saved = run_arguments(cli.build_parser(only="run").parse_args([*TINY, "--out", str(folder)]))
        saved.update(changes)
        text = json.dumps(saved)
    (folder / "run.json").write_text(text)
    return folder


def one_line_exit_2(capsys, argv) -> str:
    """The CLI in-process: exit 2 and exactly one line on stderr, naming run.json; that line."""
    line = cli_checks.one_line_exit_2(capsys, argv)
    assert "run.json" in line, line
    return line


CRAFTED = {  # the review's cases (r1, r2, r4, r5, r10), then more of the same kinds
    "deep": ("[" * 200_000, {}, "run.json"),
    "optimizer-list": (None, {"optimizer": ["x"]}, "optimizer"),
    "sigma-word": (None, {"sigma": "big"}, "sigma"),
    "seeds-mixed": (None, {"seeds": [1, "a"]}, "seeds"),
    "population-huge": (None, {"population": 10**12}, "population"),
    "nested-args": ('{"landscape_args": {"a": ' + "[" * 80 + "]" * 80 + "}}", {}, "nests deeper"),
    "seed-huge": (None, {"seed": 2**80}, "seed"),
    "seeds-repeated": (None, {"seeds": [1, 1]}, "seeds"),
    "seeds-bool": (None, {"seeds": [True]}, "seeds"),
    "seed-and-seeds": (None, {"seed": 1, "seeds": [2]}, "seed"),
    "iterations-float": (None, {"iterations": 2.5}, "iterations"),
    "iterations-true": (None, {"iterations": True}, "iterations"),
    "iterations-null": (None, {"iterations": None}, "iterations"),
    "mean-every-zero": (None, {"mean_every": 0}, "mean_every"),
    "population-every-negative": (None, {"population_every": -1}, "population_every"),
    "landscape-args-list": (None, {"landscape_args": [1]}, "landscape_args"),
    "landscape-number": (None, {"landscape": 5}, "landscape"),
    "landscape-newline": (None, {"landscape": "donut\nsecond line"}, "landscape"),
    "switch-word": (None, {"normalize": "yes"}, "normalize"),
    "choice-unknown": (None, {"update": "warp"}, "update"),
    "choice-list": (None, {"shaping": ["none"]}, "shaping"),
    "not-json": ("{", {}, "not JSON"),
    "not-an-object": ("[1, 2]", {}, "not a run file"),
}


@pytest.mark.parametrize("name", CRAFTED)
def test_a_crafted_run_file_is_one_line_and_exit_2(tmp_path, capsys, name):
    text, changes, named = CRAFTED[name]
    folder = run_file(tmp_path / "shared", text, **changes)
    line = one_line_exit_2(capsys, ["run", "--resume", str(folder)])
    assert str(folder / "run.json") in line and named in line
    assert not list(folder.glob("*.run.npz"))  # refused before any run


def test_the_population_flag_is_capped(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_:
        cli.main([*TINY, "--population", str(POPULATION_CAP + 2), "--out", str(tmp_path / "out")])
    assert exit_.value.code == 2
    assert "--population" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_a_batch_over_the_cap_is_refused(tmp_path, capsys):
    """The GA re-evaluates K candidates E times each: K x E candidates per iteration, over the cap."""
    argv = ["run", "--landscape", "donut", "--optimizer", "ga", "--elite-candidates", "10",
            "--elite-episodes", str(10**11), "--iterations", "2", "--out", str(tmp_path / "out")]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and "candidates per iteration" in err[0] and f"{POPULATION_CAP:,}" in err[0], err
    assert not (tmp_path / "out").exists()


def test_a_valid_run_resumes_and_a_hostile_run_file_in_out_does_not_stop_a_run(tmp_path, capsys):
    """A run into a folder whose run.json is not ours (too deep to parse) next to a checkpoint
    overwrites it (there is no run of ours to continue); resuming the run then finds it finished."""
    out = run_file(tmp_path / "out", "[" * 200_000)
    (out / "checkpoints").mkdir()
    (out / "checkpoints" / "someone-seed0.ckpt.npz").write_bytes(b"")
    assert cli.main([*TINY, "--out", str(out)]) == 0
    assert len(list(out.glob("*.run.npz"))) == 1
    capsys.readouterr()
    assert cli.main(["run", "--resume", str(out)]) == 0
    captured = capsys.readouterr()
    assert "every run is finished already" in captured.out and not captured.err

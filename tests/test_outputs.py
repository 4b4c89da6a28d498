"""Output files are written whole or not at all, and bad output paths are refused before any work
(issue 34, item 5); one run.json per --out, and a CMA-ES run that stopped early says so (item 8)."""

import io
import json
import os
import zipfile

import numpy as np
import pytest

from sigmascope import cli
from sigmascope.commands import run as run_command
from sigmascope.viewer import static

TINY = ["--landscape", "donut", "--optimizer", "es", "--sigma", "0.1", "--iterations", "5"]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """A tiny run's folder, its record, and a copy of the record whose landscape is not known."""
    folder = tmp_path_factory.mktemp("outputs") / "D"
    assert cli.main(["run", *TINY, "--out", str(folder)]) == 0
    (good,) = folder.glob("*.run.npz")
    bad = folder.parent / "bad.run.npz"
    with zipfile.ZipFile(good) as source, zipfile.ZipFile(bad, "w") as target:
        for info in source.infolist():
            data = source.read(info)
            if info.filename == "record.json":
                header = json.loads(data)
                header["landscape"]["name"] = "no-such-landscape"
                data = json.dumps(header).encode()
            target.writestr(info, data)  # stored, as records are
    return folder, good, bad


def refused(capsys, *arguments, code=2) -> str:
    """The command's one line on stderr, after checking its exit code."""
    assert cli.main(list(arguments)) == code
    err = capsys.readouterr().err.strip()
    assert err.startswith("sigmascope: error: ") and "\n" not in err and "Traceback" not in err, err
    return err


def no_work(monkeypatch, *targets):
    """Make each (module, name) fail loudly if it is called: the command must refuse before it."""
    for module, name in targets:
        def work(*_args, _name=name, **_kwargs):
            raise AssertionError(f"{_name} ran before the output path was checked")
        monkeypatch.setattr(module, name, work)


# -- bad output paths, refused before any work --------------------------------------------------


def test_robustness_refuses_a_folder_as_out_before_studying(runs, tmp_path, capsys, monkeypatch):
    from sigmascope.robustness import runs as robust

    _, good, _ = runs
    no_work(monkeypatch, (robust, "study_runs"), (robust, "study_runs_dynamics"))
    err = refused(capsys, "robustness", str(good), "--sigma", "0.05", "--out", str(tmp_path))
    assert f"--out {tmp_path} is a folder" in err
    (tmp_path / "a-file").write_text("")
    err = refused(capsys, "robustness", str(good), "--sigma", "0.05", "--out", str(tmp_path / "a-file" / "r.json"))
    assert "is a file, not a folder" in err


def test_report_refuses_a_folder_or_a_path_under_a_file_before_building(runs, tmp_path, capsys, monkeypatch):
    from sigmascope.robustness import report

    _, good, _ = runs
    no_work(monkeypatch, (report, "build"))
    assert "is a folder" in refused(capsys, "report", str(good), "--out", str(tmp_path))
    (tmp_path / "a-file").write_text("")
    err = refused(capsys, "report", str(good), "--out", str(tmp_path / "a-file" / "report.html"))
    assert "is a file, not a folder" in err
    (tmp_path / "r.json").mkdir()  # where the sidecar would go
    assert "not a file" in refused(capsys, "report", str(good), "--out", str(tmp_path / "r.html"))
    assert "--png" in refused(capsys, "report", str(good), "--out", str(tmp_path / "s.html"),
                              "--png", str(tmp_path / "a-file"))


def test_rerun_refuses_a_folder_as_out(runs, tmp_path, capsys):
    folder, _, _ = runs
    assert "is a folder" in refused(capsys, "rerun", str(folder), "--out", str(tmp_path))
    assert "--rerun" in refused(capsys, "run", *TINY, "--out", str(tmp_path / "r"), "--rerun", str(tmp_path))
    assert not (tmp_path / "r").exists()


def test_run_refuses_an_existing_file_as_out(tmp_path, capsys):
    (tmp_path / "a-file").write_text("mine")
    assert "is not a folder" in refused(capsys, "run", *TINY, "--out", str(tmp_path / "a-file"))
    assert (tmp_path / "a-file").read_text() == "mine"


# -- a refused run leaves no folder it made -----------------------------------------------------


def test_a_run_refused_after_its_folder_is_made_leaves_no_folder(tmp_path, capsys, monkeypatch):
    from sigmascope import orchestration
    from sigmascope.optimizers import OptimizerError

    def refuse(*_args, **_kwargs):  # as an optimizer refuses a landscape once the run has begun
        raise OptimizerError("this optimizer refuses the landscape")

    monkeypatch.setattr(orchestration, "execute", refuse)
    out = tmp_path / "new" / "runs"
    assert "refuses the landscape" in refused(capsys, "run", *TINY, "--out", str(out), "--log", str(tmp_path / "log"))
    assert list(tmp_path.iterdir()) == []  # neither --out (nor the parent it made) nor --log
    mine = tmp_path / "mine"
    mine.mkdir()  # a folder the user had stays, even empty of records
    refused(capsys, "run", *TINY, "--out", str(mine))
    assert mine.is_dir()


def test_a_view_of_a_landscape_it_cannot_show_is_refused_before_the_folder(tmp_path, capsys):
    out = tmp_path / "runs"
    err = refused(capsys, "run", "--landscape", "least-squares", "--optimizer", "es", "--iterations", "5",
                  "--view", "--out", str(out))
    assert "2-D landscapes" in err and not out.exists()


# -- whole or not at all ------------------------------------------------------------------------


def curves():
    rng = np.random.default_rng(0)
    return [(label, np.cumsum(rng.normal(size=100))) for label in ("ES", "FD")]


def interrupt_png_writing(monkeypatch):
    """matplotlib's PNG writer writes a few bytes of the file, then Ctrl-C arrives (its dry run
    into memory, which ``bbox_inches="tight"`` measures with, goes through)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    write = FigureCanvasAgg.print_png

    def half_then_interrupt(self, target, **options):
        if isinstance(target, io.BytesIO):  # what print_png takes of what savefig passes a third party
            return write(self, target, **{k: v for k, v in options.items() if k in ("metadata", "pil_kwargs")})
        if isinstance(target, (str, os.PathLike)):
            with open(target, "wb") as handle:
                handle.write(b"\x89PNG\r\n")
        else:
            target.write(b"\x89PNG\r\n")
        raise KeyboardInterrupt

    monkeypatch.setattr(FigureCanvasAgg, "print_png", half_then_interrupt)


def test_ctrl_c_while_a_picture_is_written_leaves_no_partial_png(tmp_path, monkeypatch):
    monkeypatch.setattr(static, "_cores", lambda: 1)  # drawn here, where the writer is interrupted
    kept = static.curves_png(curves(), tmp_path / "kept.png", ylabel="f")
    whole = kept.read_bytes()
    interrupt_png_writing(monkeypatch)
    for path in (tmp_path / "new.png", kept):
        with pytest.raises(KeyboardInterrupt):
            static.curves_png(curves(), path, ylabel="f")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["kept.png"]  # no new.png, no temporary file
    assert kept.read_bytes() == whole  # the picture that was there is still whole


def test_a_second_process_stopped_midway_leaves_no_temporary_files(tmp_path, monkeypatch):
    monkeypatch.setattr(static, "_cores", lambda: 2)
    path = tmp_path / "c.png"
    leftover = tmp_path / ".c.png.a1b2c3d4"  # what a write killed between its open and its rename leaves
    with pytest.raises(KeyboardInterrupt):
        with static.drawing_in_background():
            static.curves_png(curves(), path, ylabel="f")
            leftover.write_bytes(b"\x89PNG")
            raise KeyboardInterrupt
    assert not leftover.exists()
    assert not path.exists() or path.read_bytes().endswith(b"IEND\xaeB`\x82")  # absent, or whole


def test_rerun_refuses_a_bad_record_by_name_before_writing(runs, tmp_path, capsys):
    _, good, bad = runs
    out = tmp_path / "x.rrd"
    err = refused(capsys, "rerun", str(good), str(bad), "--out", str(out))
    assert str(bad) in err and "no-such-landscape" in err
    assert list(tmp_path.iterdir()) == []


def test_a_recording_that_fails_midway_leaves_no_rrd(runs, tmp_path, monkeypatch):
    from sigmascope.optimizers import RunRecord
    from sigmascope.viewer import rerun_log

    _, good, _ = runs
    record = RunRecord.load(good)
    kept = rerun_log.write([record], tmp_path / "kept.rrd")
    whole = kept.read_bytes()
    logged = rerun_log._log_run

    def then_interrupt(*args, **kwargs):
        logged(*args, **kwargs)
        raise KeyboardInterrupt

    monkeypatch.setattr(rerun_log, "_log_run", then_interrupt)
    for path in (tmp_path / "new.rrd", kept):
        with pytest.raises(KeyboardInterrupt):
            rerun_log.write([record, record], path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["kept.rrd"]
    assert kept.read_bytes() == whole


# -- one run.json per --out; CMA-ES says why it stopped -----------------------------------------


def test_a_run_into_a_folder_with_another_unfinished_run_is_refused(tmp_path, capsys):
    out = tmp_path / "runs"
    assert cli.main(["run", *TINY, "--out", str(out)]) == 0
    first = (out / "run.json").read_text()
    # Another run of other arguments into a folder of finished runs: records side by side.
    other = ["--landscape", "donut", "--optimizer", "es", "--sigma", "0.2", "--iterations", "5"]
    assert cli.main(["run", *other, "--out", str(out)]) == 0
    assert cli.main(["run", *TINY, "--out", str(out)]) == 0  # run.json names the tiny run again
    assert (out / "run.json").read_text() == first
    # The tiny run interrupted: its checkpoint waits for `run --resume`.
    saved = run_command._run_id(json.loads(first))
    (out / "checkpoints").mkdir()
    (out / "checkpoints" / f"{saved}-seed0.ckpt.npz").write_bytes(b"")
    err = refused(capsys, "run", *other, "--out", str(out))
    assert "unfinished run of other arguments" in err and f"--resume {out}" in err and "another --out" in err
    assert (out / "run.json").read_text() == first
    assert "unfinished" in refused(capsys, "run", *TINY, "--seeds", "0-1", "--out", str(out))  # its seeds too
    capsys.readouterr()
    assert cli.main(["run", *TINY, "--out", str(out)]) == 0  # the same runs again: allowed


def test_a_cma_run_that_stopped_early_says_where_and_why(tmp_path, capsys):
    assert cli.main(["run", "--landscape", "donut", "--optimizer", "cma", "--sigma", "0.1", "--iterations", "3000",
                     "--out", str(tmp_path)]) == 0
    lines = capsys.readouterr().out.splitlines()
    (at,) = [i for i, line in enumerate(lines) if line.endswith(")") and "final fitness" in line]
    stopped = lines[at + 1]
    assert stopped.startswith("  stopped at iteration ") and " of 3000: " in stopped and "tol" in stopped, lines

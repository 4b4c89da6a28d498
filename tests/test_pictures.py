"""The PNG pictures (viewer.static), drawn here and in the second process of
``drawing_in_background``, which ``sigmascope reproduce`` draws its pictures in."""

import numpy as np
import pytest

from sigmascope import cli
from sigmascope.viewer import static


@pytest.fixture(autouse=True)
def two_cores(monkeypatch):
    """The second process, whatever the machine: on one core the block would draw in-process."""
    monkeypatch.setattr(static, "_cores", lambda: 2)


def curves(seed):
    rng = np.random.default_rng(seed)
    return [(label, np.cumsum(rng.normal(size=300))) for label in ("ES", "ES", "FD")]


def bands(seed):
    rng = np.random.default_rng(seed)
    return [("ES", np.arange(20), rng.normal(size=(5, 20)))]


def test_pictures_drawn_in_the_second_process_are_the_bytes_drawn_here(tmp_path):
    here = [static.curves_png(curves(0), tmp_path / "here-curves.png", ylabel="f", log=False, title="a"),
            static.bands_png(bands(1), tmp_path / "here-bands.png", xlabel="x", ylabel="y", threshold=0.5)]
    with static.drawing_in_background():
        there = [static.curves_png(curves(0), tmp_path / "far" / "curves.png", ylabel="f", log=False, title="a"),
                 static.bands_png(bands(1), tmp_path / "far" / "bands.png", xlabel="x", ylabel="y", threshold=0.5)]
        assert static._painter is not None  # the block drew elsewhere, not here
    for mine, theirs in zip(here, there):
        assert theirs.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert theirs.read_bytes() == mine.read_bytes()
    assert static._painter is None


def test_a_picture_the_second_process_cannot_write_fails_the_block_with_its_reason(tmp_path):
    (tmp_path / "a-file").write_text("")
    with pytest.raises(static.PictureError, match="drawing the pictures failed: .*(NotADirectory|FileExists)"):
        with static.drawing_in_background():
            static.curves_png(curves(0), tmp_path / "a-file" / "curves.png", ylabel="f")
    # an OSError, so the CLI says it in one line and exits with its data-error code
    assert cli._exit_code(static.PictureError("x")) == cli._exit_code(OSError("x"))


def test_when_the_block_fails_its_pictures_are_abandoned_and_the_process_ends(tmp_path):
    with pytest.raises(RuntimeError, match="the caller's own"):
        with static.drawing_in_background():
            painter = static._painter
            static.curves_png(curves(0), tmp_path / "c.png", ylabel="f")
            raise RuntimeError("the caller's own error")
    assert painter.process.poll() is not None and not painter.folder.exists()


def test_the_second_process_finds_sigmascope_where_this_one_did_not_in_the_working_folder(tmp_path, monkeypatch):
    # A folder named sigmascope in the working folder (a checkout's own, say) must not shadow
    # the installed package in the second process.
    (tmp_path / "sigmascope").mkdir()
    (tmp_path / "sigmascope" / "__init__.py").write_text("raise ImportError('the wrong sigmascope')\n")
    monkeypatch.chdir(tmp_path)
    with static.drawing_in_background():
        path = static.curves_png(curves(0), tmp_path / "c.png", ylabel="f")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_second_process_that_died_is_a_picture_error_not_a_broken_pipe(tmp_path):
    with pytest.raises(static.PictureError, match="drawing the pictures failed"):
        with static.drawing_in_background():
            static._painter.process.kill()
            static._painter.process.wait()
            static.curves_png(curves(0), tmp_path / "c.png", ylabel="f")


def test_with_one_core_the_block_draws_here(tmp_path, monkeypatch):
    monkeypatch.setattr(static, "_cores", lambda: 1)
    with static.drawing_in_background():
        path = static.curves_png(curves(0), tmp_path / "c.png", ylabel="f")
        assert static._painter is None and path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

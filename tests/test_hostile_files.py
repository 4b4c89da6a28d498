"""Files from someone else: a record, run.json, a checkpoint or a --theta file is data, never code,
is bounded before it is read, and anything malformed is one line and exit 2 (issue 34)."""

import json
import shutil
import sys
import zipfile
from pathlib import Path

import pytest

from sigmascope import cli, landscapes, optimizers
from sigmascope.landscapes import references

FIXTURE = Path(__file__).parent / "data" / "records-v1" / "donut-openai-es-seed3.run.npz"


def rewritten(source: Path, target: Path, edit=None, header_bytes: bytes | None = None, compress=None) -> Path:
    """A copy of the record ``source`` whose record.json is ``edit(header)`` (or ``header_bytes``)."""
    with zipfile.ZipFile(source) as archive:
        members = {info.filename: archive.read(info) for info in archive.infolist()}
    header = json.loads(members["record.json"])
    if edit is not None:
        header = edit(header) or header
    members["record.json"] = header_bytes if header_bytes is not None else json.dumps(header).encode()
    with zipfile.ZipFile(target, "w", zipfile.ZIP_STORED) as archive:
        for name, data in members.items():
            archive.writestr(name, data, compress_type=compress if name == "record.json" and compress else None)
    return target


def one_line_exit_2(capsys, argv) -> str:
    """Run the CLI; it must exit 2 with one line on stderr and no traceback; that line."""
    code = cli.main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2, (argv, err)
    assert len(err) == 1 and err[0].startswith("sigmascope: error:"), err
    return err[0]


READERS = [
    ["robustness", "{path}", "--sigma", "0.05", "--perturbations", "4"],
    ["report", "{path}", "--out", "{out}/report.html", "--perturbations", "4"],
    ["view", "{path}", "--port", "0"],
    ["rerun", "{path}", "--out", "{out}/x.rrd"],
]


@pytest.fixture
def evil_module(tmp_path, monkeypatch):
    """An importable module that leaves a marker file when it is imported or called."""
    marker = tmp_path / "ran"
    (tmp_path / "evilmod.py").write_text(
        f"import pathlib\npathlib.Path({str(marker)!r}).write_text('imported')\n"
        f"def make(**kwargs):\n    pathlib.Path({str(marker)!r}).write_text('called')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(references, "_NAMED_BY_USER", set())
    yield marker
    sys.modules.pop("evilmod", None)


CRAFTED = {
    "os:system": lambda marker: {"spec": "os:system", "args": {"command": f"touch {marker}"}},
    "module:attr": lambda marker: {"spec": "evilmod:make", "args": {}},
    "function": lambda marker: {"spec": "evilmod:make", "function": True, "args": {}},
    "gym module": lambda marker: {"spec": "gym:evilmod:Evil-v0", "args": {}},
}


@pytest.mark.parametrize("command", READERS, ids=[argv[0] for argv in READERS])
@pytest.mark.parametrize("kind", CRAFTED)
def test_a_record_that_names_code_is_refused_and_nothing_runs(tmp_path, capsys, evil_module, command, kind):
    def edit(header):
        header["landscape"]["reference"] = CRAFTED[kind](evil_module)

    path = rewritten(FIXTURE, tmp_path / "crafted.run.npz", edit)
    argv = [word.format(path=path, out=tmp_path / "out") for word in command]
    line = one_line_exit_2(capsys, argv)
    assert not evil_module.exists(), "opening a record ran code it names"
    assert "--trust" in line and "code to import" in line


@pytest.mark.parametrize("command", READERS[:1] + READERS[3:], ids=["robustness", "rerun"])
def test_a_record_named_by_a_code_spec_alone_imports_nothing(tmp_path, capsys, evil_module, command):
    """No reference, but a landscape name that looks like one: never resolved from a file."""
    def edit(header):
        header["landscape"]["name"] = "evilmod:make"

    path = rewritten(FIXTURE, tmp_path / "crafted.run.npz", edit)
    line = one_line_exit_2(capsys, [word.format(path=path, out=tmp_path / "out") for word in command])
    assert not evil_module.exists() and "unknown landscape 'evilmod:make'" in line


def test_trust_names_the_code_and_then_the_record_opens(tmp_path, capsys, evil_module):
    """--trust is the user's word: the spec is imported then (here the module runs, as asked)."""
    def edit(header):
        header["landscape"]["reference"] = {"spec": "evilmod:make", "args": {}}

    path = rewritten(FIXTURE, tmp_path / "crafted.run.npz", edit)
    line = one_line_exit_2(capsys, ["robustness", str(path), "--sigma", "0.05", "--trust", "evilmod:make"])
    assert evil_module.read_text() == "called"  # imported and called, because the user named it
    assert "returned a NoneType" in line


def test_resume_does_not_import_what_run_json_names(tmp_path, capsys, evil_module):
    out = tmp_path / "out"
    out.mkdir()
    (out / "run.json").write_text(json.dumps({
        "landscape": "evilmod:make", "optimizer": "openai-es", "iterations": 3, "population_every": 0,
        "mean_every": 1, "seed": 0, "seeds": None}))
    line = one_line_exit_2(capsys, ["run", "--resume", str(out)])
    assert not evil_module.exists() and "--trust evilmod:make" in line


def test_a_users_own_task_in_the_same_process_still_opens(tmp_path):
    """Naming the spec through the API (landscapes.get) is naming it: its records open."""
    records = optimizers.run_fused(optimizers.OpenES(sigma=0.1, population_size=4), landscapes.get("donut"), 3,
                                   seeds=[0])
    assert landscapes.for_record(records[0]).name == "donut"


def test_a_gym_id_of_a_registered_environment_needs_no_trust():
    assert references.trusted("gym:CartPole-v1") and references.trusted("jax:CartPole-v1")
    assert not references.trusted("gym:evilmod:Evil-v0") and not references.trusted("os:system")


def test_an_unregistered_entry_point_name_is_refused(tmp_path, capsys):
    def edit(header):
        header["landscape"]["reference"] = {"spec": "no-such-plugin", "args": {}}

    path = rewritten(FIXTURE, tmp_path / "crafted.run.npz", edit)
    line = one_line_exit_2(capsys, ["robustness", str(path), "--sigma", "0.05"])
    assert "no-such-plugin" in line


def test_copy_is_a_valid_record(tmp_path):
    """The helper itself: an unedited copy loads as the original does."""
    copy = rewritten(FIXTURE, tmp_path / "copy.run.npz")
    assert optimizers.RunRecord.load(copy).final_fitness == optimizers.RunRecord.load(FIXTURE).final_fitness
    shutil.copy(FIXTURE, tmp_path / "plain.run.npz")

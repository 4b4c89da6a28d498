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
from sigmascope.landscapes import trusted as trust_module
from tests.cli_checks import one_line_exit_2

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
    monkeypatch.setattr(trust_module, "_NAMED_BY_USER", set())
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


# -- memory bombs: refused at once, with little memory (item 2) ------------------------------------


def peak_of(call) -> int:
    """The peak of Python's allocations (bytes) while ``call`` runs."""
    import tracemalloc

    tracemalloc.start()
    try:
        call()
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_a_deflated_record_json_bomb_is_refused_with_little_memory(tmp_path, capsys):
    """64 MiB of [],[],... deflate to about 70 KB; parsed, they took inspect to 1.7 GB."""
    bomb = b'{"format": "sigmascope-run-record", "version": 1, "x": [' + b"[]," * (22 * 2**20) + b"[]]}"
    path = rewritten(FIXTURE, tmp_path / "bomb.run.npz", header_bytes=bomb, compress=zipfile.ZIP_DEFLATED)
    assert path.stat().st_size < 1_000_000
    peak = peak_of(lambda: one_line_exit_2(capsys, ["inspect", str(path)]))
    assert peak < 20 * 2**20


def test_a_stored_record_json_of_millions_of_lists_is_refused_before_parsing(tmp_path, capsys):
    bomb = b'{"format": "sigmascope-run-record", "version": 1, "x": [' + b"[]," * (4 * 2**20) + b"[]]}"
    path = rewritten(FIXTURE, tmp_path / "lists.run.npz", header_bytes=bomb)
    peak = peak_of(lambda: one_line_exit_2(capsys, ["inspect", str(path)]))
    assert peak < 3 * len(bomb)  # the text itself, never the millions of lists it describes


def test_a_theta_npz_that_inflates_to_2_gb_is_refused_with_little_memory(tmp_path, capsys):
    """A 2 MB deflated member whose .npy header claims 2 GB of float64."""
    import io

    import numpy as np

    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(header, {"descr": "<f8", "fortran_order": False, "shape": (2**28,)})
    path = tmp_path / "bomb.npz"
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as archive:
        with archive.open("theta.npy", "w", force_zip64=True) as member:
            member.write(header.getvalue())
            zeros = bytes(2**24)
            for _ in range(2**31 // len(zeros)):
                member.write(zeros)
    assert path.stat().st_size < 4_000_000
    for landscape in (["--landscape", "donut"], ["--landscape", "gym:CartPole-v1"]):
        argv = ["robustness", "--theta", str(path), *landscape, "--sigma", "0.05"]
        peak = peak_of(lambda argv=argv: one_line_exit_2(capsys, argv))
        assert peak < 20 * 2**20
    line = one_line_exit_2(capsys, ["robustness", "--theta", str(path), "--landscape", "donut", "--sigma", "0.05"])
    assert str(path) in line and "declares 2147483776 bytes" in line


def test_a_theta_npy_of_another_dimension_is_refused_before_its_data_is_read(tmp_path, capsys):
    import numpy as np

    np.save(tmp_path / "big.npy", np.zeros(3_000_000))
    peak = peak_of(lambda: one_line_exit_2(capsys, ["robustness", "--theta", str(tmp_path / "big.npy"),
                                                    "--landscape", "donut", "--sigma", "0.05"]))
    assert peak < 5 * 2**20  # 24 MB of data never read
    # A pickled object array, written here only to check that it is refused unread (never unpickled).
    np.save(tmp_path / "objects.npy", np.array([object()]), allow_pickle=True)
    line = one_line_exit_2(capsys, ["robustness", "--theta", str(tmp_path / "objects.npy"), "--landscape", "donut",
                                    "--sigma", "0.05"])
    assert "objects.npy" in line and "only plain numbers" in line


# -- checkpoints (item 4) --------------------------------------------------------------------------


def test_a_truncated_checkpoint_is_one_line_on_resume(tmp_path, capsys):
    """``truncate -s 1000 OUT/checkpoints/*.ckpt.npz; sigmascope run --resume OUT`` was a BadZipFile traceback."""
    from sigmascope.commands import run as run_command
    from sigmascope.orchestration import checkpoint_path

    out = tmp_path / "runs"
    assert cli.main(["run", "--landscape", "pendulum-swingup", "--optimizer", "es", "--sigma", "0.05",
                     "--iterations", "4", "--out", str(out)]) == 0
    capsys.readouterr()
    for record in out.glob("*.run.npz"):  # as if the run had been killed before its end
        record.unlink()
    args = cli.build_parser().parse_args(["run", "--resume", str(out)])
    checkpoint = checkpoint_path(run_command._plan(run_command._resumed(args)), 0)
    checkpoint.parent.mkdir(parents=True, exist_ok=True)
    checkpoint.write_bytes(FIXTURE.read_bytes()[:1000])
    line = one_line_exit_2(capsys, ["run", "--resume", str(out)])
    assert str(checkpoint) in line and "not a readable checkpoint" in line


# -- a record's environment arguments are bounded too -----------------------------------------------


@pytest.mark.parametrize("args, message", [
    ({"hidden": [10**9]}, "hidden must be a list of at most 8 widths"),
    ({"episodes": 10**9}, "episodes must be an integer in \\[1, 10000\\]"),
    ({"hidden": 16}, "hidden must be a list"),
    ({"bogus": 1}, "takes no argument 'bogus'; it takes episode_steps, episodes, hidden"),
    ({"hidden": [2048] * 8}, "hold 29360128 weights between them"),
    ({"episodes": 10_000, "episode_steps": 1_000_000}, "episodes x episode_steps is 10000000000"),
])
def test_a_records_environment_arguments_cannot_ask_for_a_giant_policy(tmp_path, capsys, args, message):
    def edit(header):
        header["landscape"]["reference"] = {"spec": "jax:CartPole-v1", "args": args}

    path = rewritten(FIXTURE, tmp_path / "crafted.run.npz", edit)
    line = one_line_exit_2(capsys, ["robustness", str(path), "--sigma", "0.05"])
    assert "jax:CartPole-v1" in line
    import re

    assert re.search(message, line), line
    with pytest.raises(landscapes.LandscapeError, match=message):
        landscapes.get("gym:CartPole-v1", args)


@pytest.mark.parametrize("spec", ["jax:_src.config.sys.exit", "jax:_src.config.os.system", "gym:os:system",
                                  "jax:numpy.sum"])
def test_a_function_reference_must_name_a_module_function_the_user_named(tmp_path, capsys, spec):
    """A jax:/gym: spec names no code to the trust rule, so a function reference under one would
    have walked jax's attributes to sys.exit or os.system: refused before anything is looked up."""
    def edit(header):
        header["landscape"]["reference"] = {"spec": spec, "function": True, "args": {"dimension": 2}}

    path = rewritten(FIXTURE, tmp_path / "crafted.run.npz", edit)
    line = one_line_exit_2(capsys, ["robustness", str(path), "--sigma", "0.05"])
    assert str(path) in line and spec in line


def test_a_trusted_function_references_arguments_are_checked(tmp_path, capsys, evil_module):
    (tmp_path / "fnmod.py").write_text("import jax.numpy as jnp\ndef f(x):\n    return jnp.sum(x ** 2, axis=-1)\n")
    for args, message in [({"dimension": 2, "bogus": 1}, "does not take: bogus"),
                          ({"dimension": 10**9}, "dimension must be an integer in"),
                          ({"dimension": 2, "box": [[0.0]]}, "cannot be made again")]:
        def edit(header, args=args):
            header["landscape"]["reference"] = {"spec": "fnmod:f", "function": True, "args": args}

        path = rewritten(FIXTURE, tmp_path / "crafted.run.npz", edit)
        line = one_line_exit_2(capsys, ["robustness", str(path), "--sigma", "0.05", "--trust", "fnmod:f"])
        assert message in line, line
    sys.modules.pop("fnmod", None)


def test_millions_of_numbers_in_record_json_are_refused_before_parsing(tmp_path, capsys):
    """Numbers cost 32 bytes each parsed, for 2 bytes of text: counted, as lists are."""
    bomb = b'{"format": "sigmascope-run-record", "version": 1, "x": [' + b"1," * 9_000_000 + b"1]}"
    path = rewritten(FIXTURE, tmp_path / "numbers.run.npz", header_bytes=bomb)
    peak = peak_of(lambda: one_line_exit_2(capsys, ["inspect", str(path)]))
    assert peak < 3 * len(bomb)


def test_a_record_that_would_not_load_again_is_not_written(tmp_path):
    record = optimizers.RunRecord.load(FIXTURE)
    record.landscape = {**record.landscape, "name": "x" * 240}
    with pytest.raises(optimizers.RecordError, match="would not load again.*landscape.name"):
        record.save(tmp_path / "long")
    assert not list(tmp_path.iterdir())


def test_negative_extents_and_a_theta_without_its_landscape_are_refused_before_reading(tmp_path, capsys):
    import io

    import numpy as np

    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(header, {"descr": "<f8", "fortran_order": False, "shape": (-2, -1)})
    (tmp_path / "negative.npy").write_bytes(header.getvalue() + bytes(16))
    line = one_line_exit_2(capsys, ["robustness", "--theta", str(tmp_path / "negative.npy"), "--landscape", "donut",
                                    "--sigma", "0.05"])
    assert "negative extent" in line
    np.save(tmp_path / "big.npy", np.zeros(3_000_000))
    peak = peak_of(lambda: one_line_exit_2(capsys, ["robustness", "--theta", str(tmp_path / "big.npy"),
                                                    "--sigma", "0.05"]))
    assert peak < 5 * 2**20


# -- what passes the shapes but breaks a reader ------------------------------------------------------


@pytest.mark.parametrize("field, value", [("label", "\x1b[31mred\x1b[0m"), ("runner", "\x1b]0;title\x07"),
                                          ("label", "\ud800")])
def test_control_characters_and_lone_surrogates_are_refused(tmp_path, capsys, field, value):
    def edit(header):
        header["run"][field] = value

    path = tmp_path / "strings.run.npz"
    with zipfile.ZipFile(FIXTURE) as archive:
        members = {info.filename: archive.read(info) for info in archive.infolist()}
    header = json.loads(members["record.json"])
    edit(header)
    members["record.json"] = json.dumps(header).encode()  # ensure_ascii: the escapes survive as \\u escapes
    with zipfile.ZipFile(path, "w", zipfile.ZIP_STORED) as archive:
        for name, data in members.items():
            archive.writestr(name, data)
    for command in (["inspect", str(path)], ["robustness", str(path), "--sigma", "0.05"]):
        line = one_line_exit_2(capsys, command)
        assert f"record.json.run.{field}: a string with a control character" in line and "\x1b" not in line


def _with_arrays(**changes):
    import numpy as np

    record = optimizers.RunRecord.load(FIXTURE)
    arrays = {**record.arrays, **{k: np.asarray(v) for k, v in changes.items()}}
    return optimizers.RunRecord(record.landscape, record.optimizer, record.seed, arrays, record.final_fitness,
                                record.final_expected_fitness, record.run)


def test_records_a_reader_cannot_use_are_refused_at_load(tmp_path, capsys):
    import numpy as np

    empty = {k: np.zeros((0,) + v.shape[1:], v.dtype) for k, v in optimizers.RunRecord.load(FIXTURE).arrays.items()
             if k not in ("final_mean", "population", "population_fitness", "population_iterations")}
    record = optimizers.RunRecord.load(FIXTURE)
    cases = {
        "no iterations": optimizers.RunRecord(record.landscape, record.optimizer, 3,
                                              {**empty, "final_mean": record.final_mean}, 0.0, 0.0),
        "float population iterations": _with_arrays(population_iterations=[0.0, 5.0, 10.0, 15.0, 20.0]),
        "empty populations": _with_arrays(population=np.zeros((5, 0, 2)), population_fitness=np.zeros((5, 0))),
    }
    messages = {"no iterations": "at least one iteration", "float population iterations": "iteration numbers",
                "empty populations": "must hold candidates"}
    for name, bad in cases.items():
        path = bad.save(tmp_path / name.replace(" ", "-"))
        line = one_line_exit_2(capsys, ["robustness", str(path), "--sigma", "0.05"])
        assert messages[name] in line, (name, line)


def test_means_of_another_dimension_than_the_landscapes_are_refused(tmp_path, capsys):
    import numpy as np

    record = optimizers.RunRecord.load(FIXTURE)
    arrays = {**record.arrays, "mean": np.zeros((25, 3)), "final_mean": np.zeros(3),
              "population": np.zeros((5, 8, 3))}
    path = optimizers.RunRecord(record.landscape, record.optimizer, 3, arrays, 0.0, 0.0).save(tmp_path / "dim3")
    rerun = ["rerun", str(path), "--out", str(tmp_path / "x.rrd")]
    for command in (["robustness", str(path), "--sigma", "0.05"], rerun):
        line = one_line_exit_2(capsys, command)
        assert "have 3 parameters; its landscape 'donut' takes 2" in line


def test_observation_statistics_of_mismatched_shapes_are_refused():
    from sigmascope.landscapes.mujoco.policy import ObservationNormalizer

    good = {"count": 4.0, "total": [1.0, 2.0], "total_squares": [1.0, 4.0]}
    assert ObservationNormalizer.from_state(good).size == 2
    for bad in ({**good, "total_squares": [1.0]}, {**good, "total": [[1.0, 2.0]], "total_squares": [[1.0, 4.0]]},
                {**good, "count": float("nan")}, {**good, "count": -1.0}):
        with pytest.raises(ValueError, match="observation statistics"):
            ObservationNormalizer.from_state(bad)


@pytest.mark.parametrize("command", READERS, ids=[argv[0] for argv in READERS])
def test_every_reader_names_the_record_whose_landscape_it_cannot_make(tmp_path, capsys, command):
    def edit(header):
        header["landscape"]["name"] = "no-such-landscape"

    path = rewritten(FIXTURE, tmp_path / "unknown.run.npz", edit)
    line = one_line_exit_2(capsys, [word.format(path=path, out=tmp_path / "out") for word in command])
    assert line.startswith(f"sigmascope: error: {path}: unknown landscape 'no-such-landscape'"), line

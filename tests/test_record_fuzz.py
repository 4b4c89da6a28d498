"""A property of every command that reads run records: whatever a sender did to a record's JSON,
its arrays or its bytes, the command either reads it or says what is wrong in one line and exits
2; never a traceback (issue 34, item 3). Hypothesis mutates a valid record; the examples are
derandomized, so CI plays the same ones every time."""

import io
import json
import math
import zipfile
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sigmascope import cli
from sigmascope.commands import common

FIXTURE = Path(__file__).parent / "data" / "records-v1" / "donut-openai-es-seed3.run.npz"
TRIED: Counter = Counter()  # examples per reader and outcome
SHOWN: list | None = None  # set to [] to collect the refusals (while writing the schema)


def _members() -> dict[str, bytes]:
    with zipfile.ZipFile(FIXTURE) as archive:
        return {info.filename: archive.read(info) for info in archive.infolist()}


MEMBERS = _members()
HEADER = json.loads(MEMBERS["record.json"])

json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**70), 2**70) | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=12),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
    max_leaves=12,
)


def _paths(value, prefix=()):
    """Every path into a JSON value (tuples of keys and indices)."""
    yield prefix
    if isinstance(value, dict):
        for key, item in value.items():
            yield from _paths(item, prefix + (key,))
    elif isinstance(value, list):
        for index, item in enumerate(value):
            yield from _paths(item, prefix + (index,))


# Paths by the section they are in, so that the arrays' many entries do not crowd out the rest.
SECTIONS = {}
for _path in _paths(HEADER):
    if _path:
        SECTIONS.setdefault(_path[0], []).append(_path)


def _edited(header, path, action, value):
    header = json.loads(json.dumps(header))
    parent = header
    for step in path[:-1]:
        parent = parent[step]
    last = path[-1]
    if action == "replace":
        parent[last] = value
    elif action == "delete":
        del parent[last]
    elif action == "add" and isinstance(parent[last], dict):
        parent[last]["extra"] = value
    elif action == "wrap":
        parent[last] = [parent[last]]
    return header


class Mutated(bytes):
    """A record file's bytes, shown by the mutation that made them (hypothesis prints failing examples)."""

    def __new__(cls, data: bytes, what: str):
        made = super().__new__(cls, data)
        made.what = what
        return made

    def __repr__(self) -> str:
        return f"<{self.what}>"


@st.composite
def mutated_records(draw):
    """(description, the bytes of a record file) one mutation away from a valid record."""
    members = dict(MEMBERS)
    kind = draw(st.sampled_from(["json", "json", "json", "array", "npy header", "bytes", "truncate"]))
    if kind == "json":
        path = draw(st.sampled_from(SECTIONS[draw(st.sampled_from(sorted(SECTIONS)))]))
        action = draw(st.sampled_from(["replace", "replace", "delete", "add", "wrap"]))
        value = draw(json_values)
        members["record.json"] = json.dumps(_edited(HEADER, path, action, value), allow_nan=True).encode()
        what = f"json {action} {'.'.join(map(str, path))} = {value!r:.60}"
    elif kind == "array":
        name = draw(st.sampled_from([m for m in MEMBERS if m.endswith(".npy")]))
        dtype = draw(st.sampled_from(["<f8", "<f4", "<i4", "<i8", "|b1", "<f2", "|u1"]))
        shape = tuple(draw(st.lists(st.integers(0, 30), max_size=3).filter(lambda s: math.prod(s) <= 1000)))
        fill = draw(st.floats(allow_nan=True, allow_infinity=True, width=32))
        values = np.full(shape, fill) + np.arange(math.prod(shape)).reshape(shape)
        buffer = io.BytesIO()
        with np.errstate(invalid="ignore", over="ignore"):
            np.save(buffer, values.astype(dtype).reshape(shape))
        members[name] = buffer.getvalue()
        what = f"array {name} {dtype}{list(shape)}"
    elif kind == "npy header":
        name = draw(st.sampled_from([m for m in MEMBERS if m.endswith(".npy")]))
        data = bytearray(members[name])
        position = draw(st.integers(0, min(len(data), 128) - 1))
        data[position] = draw(st.integers(0, 255))
        members[name] = bytes(data)
        what = f"npy header byte {position} of {name}"
    elif kind == "bytes":
        name = draw(st.sampled_from(sorted(MEMBERS)))
        data = bytearray(members[name])
        for _ in range(draw(st.integers(1, 4))):
            data[draw(st.integers(0, len(data) - 1))] = draw(st.integers(0, 255))
        members[name] = bytes(data)
        what = f"bytes of {name}"
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_STORED) as archive:
        for name, data in members.items():
            archive.writestr(name, data)
    file = buffer.getvalue()
    if kind == "truncate":
        cut = draw(st.integers(0, len(file) - 1))
        file, what = file[:cut], f"truncated to {cut} bytes"
    return Mutated(file, what)


def _check(capsys, reader, argv, what):
    code = cli.main(argv)
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert code in (0, 2), (what, code, captured.err[-2000:])
    if code == 2:
        assert len(lines) == 1 and lines[0].startswith("sigmascope: error:"), (what, captured.err[-2000:])
    TRIED[reader, "read" if code == 0 else "refused in one line"] += 1
    if code == 2 and SHOWN is not None:
        SHOWN.append(f"{what}  ->  {lines[0]}")


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz")


FAST = settings(max_examples=1000, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
SLOW = settings(FAST, max_examples=100)


def _write(folder: Path, mutated: Mutated) -> Path:
    path = folder / "mutated.run.npz"
    path.write_bytes(mutated)
    return path


@FAST
@given(mutated=mutated_records())
def _inspect_each(folder, capsys, mutated):
    path = _write(folder, mutated)
    _check(capsys, "inspect", ["inspect", str(path)], mutated.what)
    _check(capsys, "inspect --json", ["inspect", "--json", str(path)], mutated.what)


@FAST
@given(mutated=mutated_records())
def _robustness_each(folder, capsys, mutated):
    _check(capsys, "robustness", ["robustness", str(_write(folder, mutated)), "--sigma", "0.05",
                                  "--perturbations", "3"], mutated.what)


@SLOW
@given(mutated=mutated_records())
def _report_rerun_and_view_each(folder, capsys, mutated):
    path = _write(folder, mutated)
    _check(capsys, "report", ["report", str(path), "--out", str(folder / "report.html"), "--perturbations", "3"],
           mutated.what)
    _check(capsys, "rerun", ["rerun", str(path), "--out", str(folder / "x.rrd")], mutated.what)
    _check(capsys, "view", ["view", str(path), "--port", "0"], mutated.what)


def _tallied(readers, run) -> None:
    """Run the property ``run`` and check its tally: every example was tried by each reader, and
    both outcomes occurred (a mutation that no reader refuses, or that every reader refuses,
    would test little). pytest -s prints the counts."""
    before = Counter(TRIED)
    run()
    tried = TRIED - before
    print("mutated records:", {f"{reader}: {outcome}": n for (reader, outcome), n in sorted(tried.items())})
    for reader in readers:
        refused, read = tried[reader, "refused in one line"], tried[reader, "read"]
        assert refused > 0 and read > 0 and refused + read >= 100, (reader, refused, read)


def test_inspect_reads_or_refuses_every_mutated_record(folder, capsys):
    _tallied(["inspect", "inspect --json"], lambda: _inspect_each(folder, capsys))


def test_robustness_reads_or_refuses_every_mutated_record(folder, capsys):
    _tallied(["robustness"], lambda: _robustness_each(folder, capsys))


def test_report_rerun_and_view_read_or_refuse_every_mutated_record(folder, capsys, monkeypatch):
    def stop_at_once():
        raise KeyboardInterrupt  # how a server is stopped: the viewer serves nothing and closes

    monkeypatch.setattr(common, "until_interrupted", stop_at_once)
    _tallied(["report", "rerun", "view"], lambda: _report_rerun_and_view_each(folder, capsys))


ISSUE_CASES = {  # the ones issue 34 found, each once for sure
    "optimizer.sigma a string": lambda h: h["optimizer"].update(sigma="0.1"),
    "optimizer not an object": lambda h: h.update(optimizer=["openai-es"]),
    "landscape not an object": lambda h: h.update(landscape="donut"),
    "run a list": lambda h: h.update(run=[1, 2]),
    "deeply nested": lambda h: h["run"].update(deep="DEEP"),  # 5000 nested lists, put in as text below
    "seed a float": lambda h: h.update(seed=3.5),
    "label a number": lambda h: h["run"].update(label=7),
    "reference args a list": lambda h: h["landscape"].update(reference={"spec": "gym:CartPole-v1", "args": [1]}),
}


@pytest.mark.parametrize("case", ISSUE_CASES)
def test_the_malformed_records_issue_34_found_are_refused_in_one_line(folder, capsys, monkeypatch, case):
    monkeypatch.setattr(common, "until_interrupted", lambda: (_ for _ in ()).throw(KeyboardInterrupt))
    header = json.loads(json.dumps(HEADER))
    ISSUE_CASES[case](header)
    path = folder / f"{case.replace(' ', '-')}.run.npz"
    with zipfile.ZipFile(path, "w", zipfile.ZIP_STORED) as archive:
        for name, data in MEMBERS.items():
            text = json.dumps(header).replace('"DEEP"', "[" * 5000 + "]" * 5000)
            archive.writestr(name, text.encode() if name == "record.json" else data)
    for argv in (["inspect", str(path)], ["robustness", str(path), "--sigma", "0.05", "--perturbations", "3"],
                 ["report", str(path), "--out", str(folder / "r.html"), "--perturbations", "3"],
                 ["view", str(path), "--port", "0"], ["rerun", str(path), "--out", str(folder / "x.rrd")]):
        code = cli.main(argv)
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 2 and len(err) == 1 and str(path) in err[0], (case, argv[0], err)

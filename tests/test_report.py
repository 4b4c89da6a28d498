"""`sigmascope robustness` and `sigmascope report`: the numbers, the file, bad input, and the
report opened in headless Chromium as a user would open it."""

import base64
import json
import os
import re
import shutil
import subprocess
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest
from needed_tools import CHROMIUM, ROOT, require, require_playwright

from sigmascope import cli, landscapes
from sigmascope.landscapes import Landscape
from sigmascope.optimizers import OpenES, run_fused
from sigmascope.robustness import report as report_module
from sigmascope.robustness import report_series


@pytest.fixture(scope="module")
def lehman_folder(lehman_results, tmp_path_factory):
    """The lehman2018 recipe's records (seeds 0-4), saved as the recipe saves them."""
    folder = tmp_path_factory.mktemp("lehman")
    for config, record in lehman_results:
        record.save(folder / config.figure / f"{config.landscape}_{config.slug}_seed{record.seed}")
    return folder


@pytest.fixture(scope="module")
def lehman_report(lehman_folder, tmp_path_factory):
    out = tmp_path_factory.mktemp("report") / "report.html"
    assert cli.main(["report", str(lehman_folder), "--out", str(out), "--sigma", "0.05"]) == 0
    return out


def test_robustness_json_has_the_promised_fields(lehman_folder, capsys):
    (record,) = lehman_folder.glob("fig5/fleeting-peaks_es-sigma0.16_seed0.run.npz")
    assert cli.main(["robustness", str(record), "--sigma", "0.05", "--perturbations", "500", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    for key in ("score", "unperturbed", "median", "quantiles", "sigma", "perturbations"):
        assert key in result
    assert result["sigma"] == 0.05 and result["perturbations"] == 500 and result["label"] == "ES sigma 0.16"
    assert result["score"] == pytest.approx(result["median"] / result["unperturbed"])
    assert set(result["quantiles"]) == {"0.05", "0.25", "0.5", "0.75", "0.95"}


def test_robustness_of_many_runs_compares_methods(lehman_folder, tmp_path, capsys):
    out = tmp_path / "robust.json"
    assert cli.main(["robustness", str(lehman_folder / "fig5"), "--sigma", "0.05", "--perturbations", "200",
                     "--out", str(out)]) == 0
    assert "score" in capsys.readouterr().out
    result = json.loads(out.read_text())
    assert len(result["runs"]) == 20 and len(result["methods"]) == 4 and len(result["comparisons"]) == 6
    es = next(m for m in result["methods"] if m["label"] == "ES sigma 0.16")
    assert es["runs"] == 5 and len(es["scores"]) + es["undefined"] == 5


def test_report_is_self_contained_and_its_sidecar_holds_the_numbers(lehman_report, lehman_folder, capsys):
    page = lehman_report.read_text()
    assert lehman_report.stat().st_size < 20e6
    # plotly.js inline, nothing loaded from anywhere.
    assert not re.search(r"<script[^>]+src=", page) and not re.search(r"<link[^>]+href=", page)
    assert "Plotly.newPlot" in page and len(page) > 3e6
    sidecar = json.loads(lehman_report.with_suffix(".json").read_text())
    names = [s["landscape"] for s in sidecar["landscapes"]]
    assert sorted(names) == sorted(["donut", "narrowing-path", "fleeting-peaks", "gradient-gap", "gradient-cliff"])
    assert len(re.findall(r'class="plotly-graph-div"', page)) == 6 * 5
    assert "most robust is" in page and any("most robust is" in line for line in sidecar["summary"])
    # The report's numbers are sigmascope robustness's numbers.
    (record,) = lehman_folder.glob("fig2/donut_es-sigma0.04_seed3.run.npz")
    capsys.readouterr()
    assert cli.main(["robustness", str(record), "--sigma", "0.05", "--json"]) == 0
    alone = json.loads(capsys.readouterr().out)
    (entry,) = [r for r in sidecar["runs"] if r["file"] == str(record)]
    assert entry["score"] == pytest.approx(alone["score"], rel=1e-12)
    assert entry["quantiles"] == pytest.approx(alone["quantiles"], rel=1e-12)


def test_report_figures_are_decimated_and_the_slider_moves_populations(lehman_folder):
    from sigmascope.optimizers import RunRecord, find_records

    loaded = [(str(p), RunRecord.load(p)) for p in find_records([lehman_folder / "fig2"])]
    built = report_module.build(loaded, sigma=0.05, perturbations=100)
    figure = built.figures["landscape-donut"]
    lines = [t for t in figure["data"] if t.get("mode") == "lines"]
    assert len(lines) == 20  # every run's trajectory (3001 means each) ...
    assert all(len(np.frombuffer(base64.b64decode(t["x"]["bdata"]), "<f4")) <= report_module.POINTS
               for t in lines)  # ... decimated to what a screen shows
    steps = figure["layout"]["sliders"][0]["steps"]
    assert 2 <= len(steps) <= report_module.FRAMES and len(figure["frames"]) == len(steps)
    assert steps[0]["args"][0] == [figure["frames"][0]["name"]]
    curves = next(s for s in built.sections if s.landscape == "donut").curves
    es = next(c for c in curves if c["label"] == "ES sigma 0.16")
    assert es["expected_source"] == "fresh samples" and es["expected_fitness"] is not None
    # Lehman Figure 3: on the donut, ES sigma 0.16 keeps its expected fitness while the mean sits in the hole.
    assert es["fitness_at_mean"][-1] < 0.05 < 0.5 < es["expected_fitness"][-1]


@pytest.fixture
def nan_landscape():
    """A registered landscape that is NaN for x > 0.2 and a record ending just short of it."""
    name = "test-nan-beyond"
    if name not in landscapes.names():
        landscapes.register(name, "NaN beyond x = 0.2", {"test"})(lambda: Landscape(
            name=name, description="NaN beyond x = 0.2", dimension=2, start=(0.15, 0.0), box=((-1, 1), (-1, 1)),
            fitness_fn=lambda thetas, key=None: jnp.where(jnp.asarray(thetas)[..., 0] > 0.2, jnp.nan, 1.0)))
    return landscapes.get(name)


@pytest.fixture
def marked_landscape():
    """A registered 2-D landscape whose name is markup (a user's own registration could be)."""
    name = "test-<b>bold</b>"
    if name not in landscapes.names():
        landscapes.register(name, "a bowl named in markup", {"test"})(lambda: Landscape(
            name=name, description="a bowl named in markup", dimension=2, start=(0.5, 0.5), box=((-1, 1), (-1, 1)),
            fitness_fn=lambda thetas, key=None: 2.0 - jnp.sum(jnp.asarray(thetas) ** 2, axis=-1)))
    return landscapes.get(name)


def test_run_landscape_and_title_strings_are_escaped_in_the_page(marked_landscape):
    records = run_fused(OpenES(sigma=0.1, population_size=8), marked_landscape, 6, seeds=[0, 1], population_every=2)
    for record in records:
        record.run["label"] = "<script>alert('run')</script>"
    built = report_module.build([(f"run{r.seed}", r) for r in records], perturbations=20,
                                title="<script>alert('title')</script>")
    page = report_module.render_html(built)
    assert "<script>alert(" not in page and "<b>bold</b>" not in page  # not in the tables, summary, ids or figures
    assert "&lt;script&gt;alert(&#39;title&#39;)&lt;/script&gt;</h1>" in page  # shown as the text it is
    assert "<td>&lt;script&gt;alert(&#39;run&#39;)&lt;/script&gt;</td>" in page
    assert 'id="section-test-&lt;b&gt;bold&lt;/b&gt;"' in page
    assert "most robust is &lt;script&gt;" in page
    assert len(re.findall(r'class="plotly-graph-div"', page)) == 6


def test_the_same_seed_gives_the_same_report_and_every_draw_follows_it(monkeypatch):
    # Few enough points kept that the slider's populations and the violins are drawn, not shown whole.
    monkeypatch.setattr(report_series, "POPULATION_POINTS", 5)
    monkeypatch.setattr(report_series, "VIOLIN_POINTS", 7)
    records = run_fused(OpenES(sigma=0.1, population_size=8), landscapes.get("donut"), 6, seeds=[0, 1],
                        population_every=2)
    loaded = [(f"run{r.seed}", r) for r in records]
    before = [r.arrays["mean"].copy() for r in records]

    def made(seed):
        built = report_module.build(loaded, perturbations=30, seed=seed)
        return json.dumps(built.data, default=report_module._jsonable), built.figures

    (data, figures), (data_again, figures_again), (_, other_figures) = made(1), made(1), made(2)
    assert data == data_again
    assert (json.dumps(figures, default=report_module._jsonable)
            == json.dumps(figures_again, default=report_module._jsonable))
    frames = [f["data"] for f in figures["landscape-donut"]["frames"]]
    assert all(len(np.frombuffer(base64.b64decode(trace["x"]["bdata"]), "<f4")) == 5
               for frame in frames for trace in frame)
    # The populations are only records (the same for both seeds): the draw alone follows the seed.
    assert frames != [f["data"] for f in other_figures["landscape-donut"]["frames"]]
    violins = [t for t in figures["perturbations-donut"]["data"] if t["type"] == "violin"]
    assert violins and violins != [t for t in other_figures["perturbations-donut"]["data"] if t["type"] == "violin"]
    assert all(np.array_equal(r.arrays["mean"], b) for r, b in zip(records, before))  # records are only read


def test_bad_input_exits_2_with_one_clear_line(lehman_folder, tmp_path, nan_landscape, capsys):
    empty = tmp_path / "empty"
    empty.mkdir()
    out = tmp_path / "out" / "report.html"
    assert cli.main(["report", str(empty), "--out", str(out)]) == 2
    assert "no run records" in capsys.readouterr().err
    broken = tmp_path / "broken"
    shutil.copytree(lehman_folder / "fig2", broken)
    (broken / "zz.run.npz").write_bytes(b"not a record")
    assert cli.main(["report", str(broken), "--out", str(out)]) == 2
    assert "zz.run.npz" in capsys.readouterr().err
    assert cli.main(["robustness", str(broken / "zz.run.npz"), "--sigma", "0.1"]) == 2
    assert "zz.run.npz" in capsys.readouterr().err
    (record,) = lehman_folder.glob("fig2/donut_es-sigma0.04_seed0.run.npz")
    assert cli.main(["robustness", str(record), "--sigma", "0"]) == 2
    assert cli.main(["report", str(record), "--out", str(tmp_path / "report.txt")]) == 2
    assert "--out must name an .html file" in capsys.readouterr().err
    (nan_record,) = run_fused(OpenES(sigma=0.01, learning_rate=1e-9, population_size=4), nan_landscape, 2, seeds=[0])
    nan_file = nan_record.save(tmp_path / "nan" / "edge")
    assert cli.main(["robustness", str(nan_file), "--sigma", "0.2"]) == 2
    err = capsys.readouterr().err
    assert str(nan_file) in err and "non-finite" in err and "Traceback" not in err
    assert not out.exists() and not out.with_suffix(".json").exists()


def test_a_failed_png_export_leaves_no_half_written_report(lehman_folder, tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("BROWSER_PATH", str(tmp_path / "no-chromium-here"))
    out = tmp_path / "report.html"
    code = cli.main(["report", str(lehman_folder / "fig6-gap"), "--out", str(out), "--png", str(tmp_path / "png"),
                     "--perturbations", "100"])
    assert code == 2
    assert "Chromium" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []  # no report, no sidecar, no pictures, no staging folder


def test_png_export_through_kaleido_and_the_system_chromium(lehman_folder, tmp_path):
    require(Path(CHROMIUM).exists(), "Chromium", "apt-get install chromium")
    from PIL import Image

    out, pictures = tmp_path / "report.html", tmp_path / "png"
    assert cli.main(["report", str(lehman_folder / "fig6-gap"), "--out", str(out), "--png", str(pictures),
                     "--perturbations", "100"]) == 0
    files = sorted(pictures.glob("*.png"))
    assert [f.stem for f in files] == sorted(f"{kind}-gradient-gap" for kind in
                                             ("landscape", "curves", "evaluations", "perturbations", "scores", "sweep"))
    for file in files:
        assert _drawn(np.asarray(Image.open(file).convert("L"))), file


def _drawn(pixels: np.ndarray) -> bool:
    """Not blank: a fair share of the picture is not background, and it is not one flat colour."""
    return float(np.mean(pixels < 235)) > 0.02 and float(pixels.std()) > 10


def test_report_in_headless_chromium_draws_every_figure_offline(lehman_report, tmp_path):
    require_playwright()
    from PIL import Image

    done = subprocess.run([shutil.which("node"), str(ROOT / "tests" / "browser" / "check_report.mjs"),
                           str(lehman_report), str(tmp_path)],
                          capture_output=True, text=True, timeout=240, cwd=ROOT,
                          env={**os.environ, "CHROMIUM": CHROMIUM})
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    result = json.loads(done.stdout.splitlines()[-1])
    assert result["pageErrors"] == [] and result["consoleErrors"] == []
    # The page asked for nothing but itself.
    assert result["requests"] == [result["url"]]
    sidecar = json.loads(lehman_report.with_suffix(".json").read_text())
    assert len(result["figures"]) == 6 * len(sidecar["landscapes"]) == 30
    assert "most robust is" in result["summary"]
    for figure in result["figures"]:
        pixels = np.asarray(Image.open(tmp_path / f"{figure}.png").convert("L"))
        assert pixels.shape[0] > 300 and pixels.shape[1] > 600, figure
        assert _drawn(pixels), f"{figure} looks blank"
    assert _drawn(np.asarray(Image.open(tmp_path / "page.png").convert("L")))


def test_per_layer_robustness_of_a_pendulum_policy(lehman_folder, tmp_path, capsys):
    from sigmascope.optimizers import GuidedES, run

    pendulum = landscapes.get("pendulum-swingup")
    record = run(GuidedES(sigma=0.01, population_size=4), pendulum, 1, seed=0)
    path = record.save(tmp_path / "pendulum")
    assert cli.main(["robustness", str(path), "--sigma", "0.05", "--per-layer", "--perturbations", "20",
                     "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["scale"] == "per-layer" and result["perturbations"] == 20
    assert result["score"] is not None  # -cost: scored against the run's start, as the report does
    assert cli.main(["robustness", str(path), "--sigma", "0.05", "--per-layer", "--perturbations", "20",
                     "--baseline", "zero", "--json"]) == 0
    zero = json.loads(capsys.readouterr().out)
    assert zero["score"] is None and "baseline" in zero["note"]  # Lehman's ratio is undefined on a cost
    assert cli.main(["robustness", str(path), "--sigma", "0.05", "--per-layer", "--perturbations", "20",
                     "--baseline", "-100", "--json"]) == 0  # below any cost this task can have
    assert json.loads(capsys.readouterr().out)["score"] is not None
    (donut,) = lehman_folder.glob("fig2/donut_es-sigma0.04_seed0.run.npz")
    assert cli.main(["robustness", str(donut), "--sigma", "0.05", "--per-layer"]) == 2
    assert "no layers" in capsys.readouterr().err

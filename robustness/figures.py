"""Plotly figures of a report, as plain figure dictionaries built from numbers.

Dictionaries rather than ``plotly.graph_objects`` because a report of 200 runs holds hundreds
of traces and validating each costs more than drawing it; arrays go in as plotly.js typed
arrays (base64 float32, ``_typed``), which keeps a report of 200 runs of 1000 iterations to a
few megabytes. Every figure is drawn from what ``robustness.report`` computed, so the JSON
sidecar and the pictures show the same numbers.
"""

from __future__ import annotations

import base64

import numpy as np

PALETTE = ("#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf",
           "#7f7f7f", "#bcbd22")
HEIGHT = 460


def colour(index: int) -> str:
    return PALETTE[index % len(PALETTE)]


def _typed(values) -> dict:
    """A plotly.js typed array: float32 little-endian, base64 (2-D arrays keep their shape)."""
    array = np.ascontiguousarray(np.asarray(values, dtype="<f4"))
    spec = {"dtype": "f4", "bdata": base64.b64encode(array.tobytes()).decode("ascii")}
    if array.ndim > 1:
        spec["shape"] = ",".join(map(str, array.shape))
    return spec


def _layout(title: str, xaxis: str, yaxis: str, **more) -> dict:
    return {
        "title": {"text": title, "x": 0.01, "font": {"size": 15}},
        "xaxis": {"title": {"text": xaxis}, "gridcolor": "#e5e5e5", "zeroline": False},
        "yaxis": {"title": {"text": yaxis}, "gridcolor": "#e5e5e5", "zeroline": False},
        "height": HEIGHT,
        "margin": {"l": 70, "r": 20, "t": 50, "b": 55},
        "legend": {"font": {"size": 11}},
        "plot_bgcolor": "white",
        "paper_bgcolor": "white",
        **more,
    }


def landscape_map(name: str, grid: dict, trajectories: list[dict], populations: dict | None) -> dict:
    """Heatmap of the fitness with every run's mean trajectory; when populations were kept, a
    slider shows the population (and each run's mean) at iteration t."""
    data = [{
        "type": "heatmap", "x": _typed(grid["x"]), "y": _typed(grid["y"]), "z": _typed(grid["z"]),
        "colorscale": "Viridis", "colorbar": {"title": {"text": "fitness"}}, "hoverinfo": "skip",
    }]
    shown = set()
    for run in trajectories:
        data.append({
            "type": "scatter", "mode": "lines", "x": _typed(run["x"]), "y": _typed(run["y"]),
            "line": {"color": run["colour"], "width": 1.5}, "name": run["label"], "legendgroup": run["label"],
            "showlegend": run["label"] not in shown,
            "hovertemplate": f"{run['label']} seed {run['seed']}<extra></extra>",
        })
        shown.add(run["label"])
    layout = _layout(f"{name}: mean trajectories", "x", "y")
    (x0, x1), (y0, y1) = grid["box"]
    layout["xaxis"].update(range=[x0, x1], constrain="domain")
    layout["yaxis"].update(range=[y0, y1], scaleanchor="x", constrain="domain")
    layout["legend"].update(orientation="h", x=0, y=1.0, yanchor="bottom")
    layout["margin"]["t"] = 80
    figure = {"data": data, "layout": layout}
    if populations:
        first = len(data)
        for group in populations["groups"]:
            frame = group["frames"][0]
            data.append({"type": "scatter", "mode": "markers", "x": _typed(frame["x"]), "y": _typed(frame["y"]),
                         "marker": {"color": group["colour"], "size": 4, "opacity": 0.6, "line": {"width": 0}},
                         "name": f"{group['label']}: population", "legendgroup": group["label"], "showlegend": False,
                         "hoverinfo": "skip"})
        traces = list(range(first, len(data)))
        frames, steps = [], []
        for k, iteration in enumerate(populations["iterations"]):
            frames.append({"name": str(iteration), "traces": traces, "data": [
                {"x": _typed(g["frames"][k]["x"]), "y": _typed(g["frames"][k]["y"])} for g in populations["groups"]
            ]})
            steps.append({"label": str(iteration), "method": "animate", "args": [[str(iteration)], {
                "mode": "immediate", "frame": {"duration": 0, "redraw": False}, "transition": {"duration": 0}}]})
        figure["frames"] = frames
        layout["sliders"] = [{"active": 0, "steps": steps, "currentvalue": {"prefix": "population at iteration "},
                              "pad": {"t": 45}, "len": 0.95}]
        layout["height"] = HEIGHT + 90
        layout["margin"]["b"] = 120
    return figure


def fitness_curves(name: str, curves: list[dict]) -> dict:
    """Lehman Figure 3: fitness at the mean (solid) and expected fitness (dashed), median over
    each method's runs, against iterations."""
    data = []
    for curve in curves:
        data.append({"type": "scatter", "mode": "lines", "x": _typed(curve["iterations"]),
                     "y": _typed(curve["fitness_at_mean"]), "name": f"{curve['label']}: at the mean",
                     "legendgroup": curve["label"], "line": {"color": curve["colour"], "width": 2}})
        if curve["expected_fitness"] is not None:
            data.append({"type": "scatter", "mode": "lines", "x": _typed(curve["iterations"]),
                         "y": _typed(curve["expected_fitness"]), "name": f"{curve['label']}: expected",
                         "legendgroup": curve["label"], "line": {"color": curve["colour"], "width": 2, "dash": "dash"}})
    return {"data": data, "layout": _layout(
        f"{name}: fitness at the mean (solid) and expected fitness (dashed), median of runs", "iteration", "fitness")}


def learning_curves(name: str, curves: list[dict]) -> dict:
    """Fitness at the mean against evaluations: each method's median and inter-quartile band."""
    data = []
    for curve in curves:
        x = np.asarray(curve["evaluations"], dtype=float)
        band_x = np.concatenate([x, x[::-1]])
        band_y = np.concatenate([np.asarray(curve["q75"]), np.asarray(curve["q25"])[::-1]])
        data.append({"type": "scatter", "mode": "lines", "x": _typed(band_x), "y": _typed(band_y), "fill": "toself",
                     "fillcolor": curve["colour"], "opacity": 0.2, "line": {"width": 0}, "hoverinfo": "skip",
                     "legendgroup": curve["label"], "showlegend": False, "name": f"{curve['label']} IQR"})
        data.append({"type": "scatter", "mode": "lines", "x": _typed(x), "y": _typed(curve["median"]),
                     "name": curve["label"], "legendgroup": curve["label"],
                     "line": {"color": curve["colour"], "width": 2}})
    return {"data": data, "layout": _layout(
        f"{name}: fitness at the mean against evaluations (median and inter-quartile range of runs)",
        "evaluations", "fitness")}


def perturbation_violins(name: str, groups: list[dict], sigma: float) -> dict:
    """Lehman Figures 7/8: each method's distribution of perturbed fitness (all its runs
    pooled), with its runs' unperturbed fitness as diamonds."""
    data = []
    for group in groups:
        data.append({"type": "violin", "y": _typed(group["perturbed"]), "name": group["label"],
                     "line": {"color": group["colour"]}, "box": {"visible": True}, "meanline": {"visible": False},
                     "points": False, "spanmode": "hard", "legendgroup": group["label"]})
        data.append({"type": "scatter", "mode": "markers", "x": [group["label"]] * len(group["unperturbed"]),
                     "y": _typed(group["unperturbed"]), "marker": {"symbol": "diamond", "color": "black", "size": 7},
                     "name": "unperturbed", "legendgroup": "unperturbed", "showlegend": group is groups[0]})
    return {"data": data, "layout": _layout(
        f"{name}: fitness of perturbed final means (sigma {sigma:g}); diamonds: unperturbed", "method", "fitness",
        violinmode="overlay")}


def score_boxes(name: str, groups: list[dict]) -> dict:
    """Each method's robustness scores, one point per run (Lehman Figure 8)."""
    data = [{"type": "box", "y": _typed(group["scores"]), "name": group["label"], "boxpoints": "all",
             "jitter": 0.4, "pointpos": 0, "marker": {"color": group["colour"], "size": 6},
             "line": {"color": group["colour"]}} for group in groups]
    return {"data": data, "layout": _layout(f"{name}: robustness score of each run", "method", "score")}


def sigma_sweep(name: str, curves: list[dict]) -> dict:
    """Median robustness score of each method's runs against the perturbation scale."""
    data = [{"type": "scatter", "mode": "lines+markers", "x": curve["sigmas"], "y": curve["median_scores"],
             "name": curve["label"], "line": {"color": curve["colour"], "width": 2}} for curve in curves]
    layout = _layout(f"{name}: robustness against the perturbation scale (median of runs)", "sigma", "score")
    sigmas = curves[0]["sigmas"] if curves else []
    layout["xaxis"].update(type="log", tickvals=sigmas, ticktext=[f"{s:g}" for s in sigmas])
    return {"data": data, "layout": layout}


def score_scatter(name: str, pairs: list[dict], colours: dict[str, str], correlation: dict) -> dict:
    """Each run's parameter-robustness score (x) against its dynamics-robustness score (y),
    one colour per method; the title gives Spearman's rho and its interval."""
    data = []
    for label in dict.fromkeys(p["label"] for p in pairs):
        shown = [p for p in pairs if p["label"] == label and None not in (p["parameter_score"], p["dynamics_score"])]
        data.append({"type": "scatter", "mode": "markers", "name": label,
                     "x": [p["parameter_score"] for p in shown], "y": [p["dynamics_score"] for p in shown],
                     "text": [f"seed {p['seed']}" for p in shown], "marker": {"color": colours[label], "size": 9},
                     "hovertemplate": f"{label} %{{text}}<br>parameters %{{x:.3f}}<br>world %{{y:.3f}}<extra></extra>"})
    if correlation["rho"] is None:
        told = correlation["notes"][0]
    else:
        interval = correlation["interval"]
        told = f"Spearman rho {correlation['rho']:.2f}" + (
            f" (95 % CI {interval[0]:.2f} to {interval[1]:.2f})" if interval else "") + f", {correlation['n']} runs"
    return {"data": data, "layout": _layout(f"{name}: each run's two robustness scores; {told}",
                                            "parameter-robustness score", "dynamics-robustness score")}


def factor_sweep(name: str, factor: str, curves: list[dict]) -> dict:
    """Return against one dynamics factor's value: each method's median over its runs of the
    runs' median returns, with the runs' inter-quartile band."""
    data = []
    for curve in curves:
        x = np.asarray(curve["values"], dtype=float)
        data.append({"type": "scatter", "mode": "lines", "x": np.concatenate([x, x[::-1]]).tolist(),
                     "y": np.concatenate([curve["q75"], curve["q25"][::-1]]).tolist(), "fill": "toself",
                     "fillcolor": curve["colour"], "opacity": 0.2, "line": {"width": 0}, "hoverinfo": "skip",
                     "legendgroup": curve["label"], "showlegend": False, "name": f"{curve['label']} IQR"})
        data.append({"type": "scatter", "mode": "lines+markers", "x": x.tolist(), "y": curve["median"],
                     "name": curve["label"], "legendgroup": curve["label"],
                     "line": {"color": curve["colour"], "width": 2}})
    return {"data": data, "layout": _layout(f"{name}: return against {factor} (median and IQR of runs)", factor,
                                            "return")}

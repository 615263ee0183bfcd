"""A campaign's table as pictures and a summary: what a person reads at a glance.

:func:`write_report` reads DIR's table (:class:`~mpc.campaign.store.ResultStore`) and writes

- ``heatmaps.png``: per controller (columns), the success rate and the median final error
  over mismatch (rows) x noise (columns), each cell annotated;
- ``distributions.png``: per metric of the spec's ``report.metrics``, a box plot per grid
  point (controller | mismatch | noise), log scale;
- ``step_times.png``: histograms of the per-scenario median and p99 step time per controller;
- ``summary.json``: per grid point the count, success rate, failed scenarios and the
  quantiles of every metric, and the campaign's totals.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np

from mpc.campaign.spec import METRICS, CampaignError
from mpc.campaign.store import ResultStore
from mpc.control.plotting import JOINT_LABELS, label_unit
from mpc.exceptions import ProblemError
from mpc.presets.catalogue import problem_entry
from toolkit.results import readable_log_axis, save_figure, write_json

logger = logging.getLogger(__name__)

__all__ = ["summarise", "write_report"]


def _columns(table: Any) -> dict[str, np.ndarray]:
    return {name: np.asarray(table.column(name).to_pylist(), dtype=object if table.schema.field(name).type == "string"
                             else None) for name in table.column_names}


def _mismatch_order(labels: set[str]) -> list[str]:
    def key(s: str) -> tuple[int, float, str]:
        try:
            return (0, float(s), s)
        except ValueError:
            return (1, 0.0, s)

    return sorted(labels, key=key)


def _groups(c: dict[str, np.ndarray]) -> list[tuple[str, str, str, float]]:
    """(robot, controller, mismatch, noise) of every grid point, in a stable order."""
    keys = {(r, k, m, float(n)) for r, k, m, n in zip(c["robot"], c["controller"], c["mismatch"], c["noise_std"])}
    order = {m: i for i, m in enumerate(_mismatch_order({k[2] for k in keys}))}
    return sorted(keys, key=lambda k: (k[0], k[1], order[k[2]], k[3]))


def _metric_units(c: dict[str, np.ndarray], sel: np.ndarray | None = None) -> dict[str, str]:
    """The unit of every metric over the problems of the table's rows (``sel``: a mask of
    them, default all), from each problem's setup (its plot labels; a frame task's final
    error is in m); several are joined by ' | '."""
    found: dict[str, list[str]] = {m: [] for m in METRICS}
    rows = np.ones(len(c["problem"]), dtype=bool) if sel is None else sel
    for problem, robot in sorted({(str(p), str(r)) for p, r in zip(c["problem"][rows], c["robot"][rows])}):
        try:
            _, setup = problem_entry(problem).setup(robot)
        except ProblemError:  # a problem this version does not know: no unit to name
            continue
        labels = setup.plot_labels or JOINT_LABELS
        q, v, u = (label_unit(labels[k][1]) for k in range(3))
        units = {"final_error": "m" if setup.cartesian else f"{q}; {v}", "rms_error": q, "max_torque": u,
                 "constraint_violation": f"{q}, {v} or {u}, the bound's"}
        for metric, unit in units.items():
            if unit not in found[metric]:
                found[metric].append(unit)
    out = {m: " | ".join(units) for m, units in found.items()}
    out.update({m: "s" for m in METRICS if m.endswith("_s")})
    return out


def _metric_label(metric: str, units: dict[str, str]) -> str:
    """'final error [rad; rad/s]': a metric's name and its unit (times in s)."""
    name = metric[:-2] if metric.endswith("_s") else metric
    unit = units.get(metric, "")
    return name.replace("_", " ") + (f" [{unit}]" if unit else "")


def _quantiles(x: np.ndarray) -> dict[str, float]:
    x = x[np.isfinite(x)]
    if not x.size:
        return {"median": float("nan"), "p10": float("nan"), "p90": float("nan"), "max": float("nan")}
    p10, p50, p90 = np.percentile(x, [10, 50, 90])
    return {"median": float(p50), "p10": float(p10), "p90": float(p90), "max": float(np.max(x))}


def summarise(table: Any) -> dict[str, Any]:
    """The JSON summary of a results table (see the module docstring)."""
    c = _columns(table)
    points = []
    for robot, ctrl, mm, noise in _groups(c):
        sel = (c["robot"] == robot) & (c["controller"] == ctrl) & (c["mismatch"] == mm) & (c["noise_std"] == noise)
        ok = c["status"][sel] == "ok"
        points.append({"robot": robot, "controller": ctrl, "mismatch": mm, "noise_std": noise,
                       "scenarios": int(sel.sum()), "errors": int((~ok).sum()),
                       "success_rate": float(np.mean(c["success"][sel].astype(bool))),
                       **{m: _quantiles(c[m][sel].astype(float)) for m in METRICS}})
    n = table.num_rows
    return {"scenarios": n, "errors": int(np.sum(c["status"] != "ok")) if n else 0,
            "success_rate": float(np.mean(c["success"].astype(bool))) if n else float("nan"),
            "controllers": sorted(set(c["controller"])) if n else [], "grid_points": points,
            "error_examples": sorted({str(e) for e in c["error"][c["status"] != "ok"]})[:10] if n else []}


def _heatmaps(c: dict[str, np.ndarray], path: Path) -> Path:
    import matplotlib.pyplot as plt

    panels = sorted({(r, k) for r, k in zip(c["robot"], c["controller"])})
    mms = _mismatch_order(set(c["mismatch"]))
    noises = sorted({float(n) for n in c["noise_std"]})
    fe_all = c["final_error"].astype(float)
    fe_all = fe_all[np.isfinite(fe_all) & (fe_all > 0)]
    # One colour scale for every controller's error panel, so that colours compare across panels.
    lo, hi = (np.log10(fe_all.min()), np.log10(fe_all.max())) if fe_all.size else (None, None)
    fig, axes = plt.subplots(2, len(panels), figsize=(3.2 * len(panels) + 1, 5.6), squeeze=False)
    for j, (robot, ctrl) in enumerate(panels):
        rate = np.full((len(mms), len(noises)), np.nan)
        err = np.full_like(rate, np.nan)
        for a, m in enumerate(mms):
            for b, n in enumerate(noises):
                sel = (c["robot"] == robot) & (c["controller"] == ctrl) & (c["mismatch"] == m) & (c["noise_std"] == n)
                if sel.any():
                    rate[a, b] = np.mean(c["success"][sel].astype(bool))
                    fe = c["final_error"][sel].astype(float)
                    err[a, b] = np.median(fe[np.isfinite(fe)]) if np.isfinite(fe).any() else np.nan
        unit = _metric_units(c, (c["robot"] == robot) & (c["controller"] == ctrl))["final_error"]
        error_label = f"log10 of the median final error [{unit or 'its unit'}]"
        for i, (data, label, cmap, fmt) in enumerate(((rate, "success rate [share of the scenarios]", "RdYlGn",
                                                       "{:.0%}"), (np.log10(err), error_label, "viridis", "{:.2f}"))):
            ax = axes[i, j]
            im = ax.imshow(data, cmap=cmap, aspect="auto", vmin=0 if i == 0 else lo, vmax=1 if i == 0 else hi)
            for a in range(len(mms)):
                for b in range(len(noises)):
                    if np.isfinite(data[a, b]):
                        r, g, bl, _ = im.cmap(im.norm(data[a, b]))  # white text on a dark cell
                        ax.text(b, a, fmt.format(data[a, b]), ha="center", va="center", fontsize=8,
                                color="white" if 0.299 * r + 0.587 * g + 0.114 * bl < 0.5 else "black")
            ax.set_xticks(range(len(noises)), [f"{n:.3g}" for n in noises])
            ax.set_yticks(range(len(mms)), mms)
            ax.set_xlabel("noise std [rad]")
            ax.set_ylabel("mismatch")
            ax.set_title(f"{ctrl} ({robot})\n{label}", fontsize=9)
            fig.colorbar(im, ax=ax, fraction=0.046).set_label("share" if i == 0 else "log10", fontsize=8)
    fig.tight_layout()
    return save_figure(fig, path)


def _distributions(c: dict[str, np.ndarray], metrics: list[str], path: Path, units: dict[str, str]) -> Path:
    import matplotlib.pyplot as plt

    groups = _groups(c)
    fig, axes = plt.subplots(len(metrics), 1, figsize=(max(6.0, 0.55 * len(groups) + 2), 3.0 * len(metrics)),
                             squeeze=False)
    labels = [f"{k} | {m} | {n:.3g}" for _, k, m, n in groups]
    for ax, metric in zip(axes[:, 0], metrics):
        data = []
        for robot, ctrl, mm, noise in groups:
            sel = (c["robot"] == robot) & (c["controller"] == ctrl) & (c["mismatch"] == mm) & (c["noise_std"] == noise)
            x = c[metric][sel].astype(float)
            x = x[np.isfinite(x) & (x > 0)]
            data.append(x if x.size else np.array([np.nan]))
        ax.boxplot(data, showfliers=True)
        ax.set_xticks(range(1, len(labels) + 1), labels, rotation=60, ha="right", fontsize=7)
        if any(np.isfinite(x).any() for x in data):
            ax.set_yscale("log")
            readable_log_axis(ax.yaxis)
        else:  # every scenario failed (or measured 0): nothing to draw on a log scale
            ax.text(0.5, 0.5, "no positive values", transform=ax.transAxes, ha="center", va="center")
        ax.set_ylabel(_metric_label(metric, units))
        ax.set_title(f"{_metric_label(metric, units)} per grid point (controller | mismatch | noise std [rad])",
                     fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    return save_figure(fig, path)


def _step_times(c: dict[str, np.ndarray], path: Path) -> Path:
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for ax, metric, what in zip(axes, ("step_time_median_s", "step_time_p99_s"), ("median", "99th percentile")):
        ax.set_title(f"{what} of the step times per scenario [ms]", fontsize=9)
        ax.set_xlabel(f"{what} step time [ms]")
        ax.set_ylabel("scenarios")
        x_all = c[metric].astype(float)
        ok = np.isfinite(x_all) & (x_all > 0)
        if not ok.any():
            ax.text(0.5, 0.5, "no step times", ha="center", va="center", transform=ax.transAxes)
            continue
        bins = np.logspace(np.log10(x_all[ok].min()), np.log10(x_all[ok].max()) + 1e-9, 40)
        for ctrl in sorted(set(c["controller"])):
            x = x_all[(c["controller"] == ctrl) & ok]
            if x.size:
                ax.hist(x * 1e3, bins=bins * 1e3, alpha=0.6, label=ctrl)
        ax.set_xscale("log")
        readable_log_axis(ax.xaxis)
        ax.yaxis.set_major_locator(MaxNLocator(integer=True))
        ax.legend(fontsize=8)
    fig.tight_layout()
    return save_figure(fig, path)


def write_report(root: str | Path, out: str | Path | None = None) -> dict[str, Path]:
    """The PNGs and summary.json of the campaign in ``root`` (written to ``out``, default
    ``root``); returns their paths by name."""
    store = ResultStore(root)
    if not store.root.is_dir():
        raise CampaignError(f"{store.root}: no such campaign directory")
    table = store.read()
    if table.num_rows == 0:
        raise CampaignError(f"{store.root}: no results yet (run the campaign first)")
    dest = Path(out) if out is not None else store.root
    dest.mkdir(parents=True, exist_ok=True)
    spec = store.read_spec() or {}
    metrics = (spec.get("report") or {}).get("metrics") or ["final_error", "rms_error"]
    c = _columns(table)
    paths = {"heatmaps": _heatmaps(c, dest / "heatmaps.png"),
             "distributions": _distributions(c, list(metrics), dest / "distributions.png", _metric_units(c)),
             "step_times": _step_times(c, dest / "step_times.png")}
    summary = summarise(table)
    summary["campaign"] = spec.get("name", "")
    paths["summary"] = Path(write_json(dest / "summary.json", summary))
    return paths

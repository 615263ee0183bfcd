"""The cost study as a picture: operation counts against n, log-log, with the seed's formulas."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..results import readable_log_axis, save_figure
from .counting import SEED_FORMULA_TEXT, SEED_FORMULAS
from .result import CostStudyResult

__all__ = ["plot_cost_study"]

_STYLE = {
    "lagrange": ("tab:red", "o"),
    "lagrange_jtimes": ("tab:orange", "v"),
    "lagrange_uk": ("tab:purple", "D"),
    "dalembert": ("tab:blue", "s"),
    "newton_euler": ("tab:green", "^"),
}
_FAMILY_COLOR = {"lagrange": "tab:purple", "dalembert": "tab:blue", "newton_euler": "tab:green"}


def plot_cost_study(result: CostStudyResult, path: str | Path) -> Path:
    """Write a PNG: multiplications and additions per point vs n (log-log), our counts as
    markers, the seed's formulas as dashed lines. Returns the path written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    ns_all = sorted({r.n for r in result.rows})
    grid = np.linspace(min(ns_all), max(ns_all), 200)
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.8), sharey=True)
    for ax, kind, idx in ((axes[0], "multiplications", 0), (axes[1], "additions", 1)):
        for name in result.formulations:
            sel = sorted((r for r in result.rows if r.formulation == name), key=lambda r: r.n)
            color, marker = _STYLE.get(name, ("black", "x"))
            p = result.exponents.get(name, {}).get(kind)
            label = name if p is None else f"{name} (∝ n$^{{{p:.2f}}}$)"
            pts = [(r.n, getattr(r.counts, kind)) for r in sel if getattr(r.counts, kind) > 0]  # log axes
            ax.loglog([n for n, _ in pts], [c for _, c in pts], marker=marker, color=color, linestyle="-",
                      label=label)
        for fam, formulas in SEED_FORMULAS.items():
            ax.loglog(grid, [formulas[idx](n) for n in grid], linestyle="--", color=_FAMILY_COLOR[fam],
                      alpha=0.7, label=f"seed {fam}: {SEED_FORMULA_TEXT[fam][idx]}")
        ax.set_xlabel("number of joints n")
        ax.set_title(f"{kind} per trajectory point [operations]")
        ax.grid(True, which="both", alpha=0.3)
        readable_log_axis(ax.xaxis)  # n = 1, 2, 5, 10, not 2 x 10^0
    axes[0].set_ylabel("operations per point")
    for ax in axes:
        ax.legend(fontsize=7, loc="upper left")
    return save_figure(fig, path, f"Cost of the inverse dynamics τ(q, q̇, q̈), random serial chains (seed {result.seed})",
                       dpi=120)

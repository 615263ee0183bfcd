"""mpc.campaign.report: the campaign's figures name their units, from each problem's setup
(a frame task's error in m, a joint-space one in rad; rad/s), and their log axes are labelled."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pyarrow")

from mpc.campaign import ResultStore, write_report  # noqa: E402
from mpc.campaign import report  # noqa: E402
from mpc.campaign.store import SCHEMA  # noqa: E402


@pytest.fixture
def figures(monkeypatch):
    """The figures the report saves (inspectable after they are closed)."""
    saved = []
    real = report.save_figure

    def capture(fig, path, title=None, **kw):
        saved.append(fig)
        return real(fig, path, title, **kw)

    monkeypatch.setattr(report, "save_figure", capture)
    return saved


def _rows():
    rng = np.random.default_rng(3)
    blank = {name: None for name in SCHEMA.names}
    rows = []
    for problem, robot, controller in (("rest-to-rest", "planar_2dof", "ctc"), ("circle", "panda", "rti")):
        for draw in range(4):
            for mismatch in ("0", "0.2"):
                rows.append({**blank, "scenario_id": f"{controller}-{mismatch}-{draw}", "campaign": "units",
                             "problem": problem, "robot": robot, "controller": controller, "kind": controller,
                             "mismatch": mismatch, "noise_std": 0.0, "draw": draw, "status": "ok", "error": "",
                             "success": bool(draw % 2), "final_error": float(rng.uniform(1e-3, 2e-3)),
                             "rms_error": float(rng.uniform(0.1, 0.2)), "max_torque": 10.0,
                             "constraint_violation": 0.0, "step_time_median_s": float(rng.uniform(2.6e-4, 3e-4)),
                             "step_time_p99_s": float(rng.uniform(5e-4, 6e-4)), "steps": 10, "failed_steps": 0,
                             "wall_time_s": 1.0})
    return rows


def test_the_reports_figures_name_the_units_of_each_problem(tmp_path, figures):
    store = ResultStore(tmp_path / "out")
    store.append(_rows())
    paths = write_report(store.root)
    assert set(paths) == {"heatmaps", "distributions", "step_times", "summary"}
    heatmaps, distributions, step_times = figures
    errors = sorted(a.get_title() for a in heatmaps.axes if "final error" in a.get_title())
    assert errors == ["ctc (planar_2dof)\nlog10 of the median final error [rad; rad/s]",
                      "rti (panda)\nlog10 of the median final error [m]"]  # the circle's is its frame's
    labels = [a.get_ylabel() for a in distributions.axes]
    assert labels == ["final error [m | rad; rad/s]", "rms error [rad]"]
    for ax in step_times.axes:
        assert "[ms]" in ax.get_title() and "[ms]" in ax.get_xlabel()
        # Under a decade of step times: at least two labelled ticks inside the axis, none over another.
        lo, hi = ax.get_xlim()
        inside = [t for t in ax.get_xticks() if lo <= t <= hi]
        assert len(inside) >= 2
        assert not any(label.get_text() for label in ax.get_xminorticklabels())

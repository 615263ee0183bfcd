"""mpc.nlp.plan: a plan's verdict (solved, acceptable, failed), its one-line diagnosis, its
checks, and both in the summary and the JSON."""

import dataclasses
import json

import numpy as np
import pytest

from mpc.nlp.diagnosis import SolverStop
from mpc.nlp.plan import VERDICTS, Plan
from mpc.nlp.solver import OCPSolver
from mpc.presets.problems import seed_problem


@pytest.fixture(scope="module")
def solver():
    return OCPSolver(seed_problem("tracking", steps=20, substeps=2), "ipopt", compile=False)


@pytest.fixture(scope="module")
def plans(solver):
    """A solved plan, one stopped at the iteration limit that meets its checks, one that does not."""
    return {"solved": solver.solve(), "acceptable": solver.solve(max_iter=18), "failed": solver.solve(max_iter=5)}


def test_each_verdict(plans):
    assert [plans[v].verdict for v in VERDICTS] == list(VERDICTS)
    assert plans["solved"].success and not plans["acceptable"].success and not plans["failed"].success
    assert plans["solved"].diagnosis == ""  # a quick solve needs no explanation
    acceptance = plans["acceptable"].acceptance
    assert acceptance.passed and not acceptance.failed and len(acceptance.checks) == 4
    assert not plans["failed"].acceptance.passed and plans["failed"].acceptance.failed[0].startswith("defects")


def test_the_summary_ends_with_the_diagnosis(plans):
    summary = plans["failed"].summary()
    assert "FAILED (Maximum_Iterations_Exceeded)" in summary.splitlines()[0]
    assert summary.splitlines()[-1] == f"  why: {plans['failed'].diagnosis}"
    assert "why:" not in plans["failed"].summary(diagnosis=False)
    head = plans["acceptable"].summary().splitlines()
    assert "acceptable (Maximum_Iterations_Exceeded)" in head[0] and head[-1].startswith("  note: ipopt stopped")


def test_the_json_carries_the_verdict_the_diagnosis_and_the_stop(plans, tmp_path):
    data = json.loads(plans["acceptable"].save_json(tmp_path / "plan.json").read_text())
    assert data["verdict"] == "acceptable" and data["diagnosis"] == plans["acceptable"].diagnosis
    assert data["stop"]["cause"] == "iteration limit" and data["stop"]["max_iter"] == 18
    assert data["stop"]["dual_infeasibility"] > 0 and data["stop"]["max_wall_time"] == 60.0


def test_a_plan_built_by_hand_is_judged_by_its_success(plans):
    plan = plans["acceptable"]
    by_hand = Plan(**{f.name: getattr(plan, f.name) for f in dataclasses.fields(Plan) if f.name != "_context"})
    assert by_hand.verdict == "failed"  # no problem to check it against
    assert by_hand.diagnosis.startswith("ipopt stopped at its iteration limit (18")
    no_stop = dataclasses.replace(by_hand, stop=None)
    assert no_stop.verdict == "failed" and no_stop.diagnosis == "ipopt did not converge (Maximum_Iterations_Exceeded)"
    assert dataclasses.replace(no_stop, success=True).verdict == "solved"


def test_a_slow_solve_says_why():
    stop = SolverStop("converged")
    plan = Plan(objective="tracking", integrator="rk4", steps=10, substeps=1, solver="ipopt", success=True,
                status="Solve_Succeeded", iterations=590, solve_time_s=66.0, build_time_s=1.0, wall_time_s=67.0,
                cost=1.0, T=1.0, t=np.linspace(0, 1, 11), x=np.zeros((11, 4)), u=np.zeros((10, 2)),
                constraint_violation=0.0, terminal_error=0.0, stop=stop,
                extra={"hessian": "exact", "codegen": {"compiled": False, "reason": "generated C too large (4.6 MB)"}})
    line = plan.diagnosis
    assert line.startswith("the solve took 66 s: 590 iterations in 66 s, 0.11 s each")
    assert "virtual machine (generated C too large (4.6 MB))" in line and "--hessian gauss-newton" in line
    assert "many iterations" in line and "\n" not in line


@pytest.mark.parametrize("verdict", ["solved", "acceptable"])
def test_a_plan_whose_meshes_touch_fails_naming_the_pair(plans, verdict):
    approach = {"min_distance": -0.004, "pair": ["hand_0", "box"], "links": ["hand", "box"], "index": 7, "time": 0.31,
                "samples": 2001, "along": "feedback replay, 50 RK4 steps per interval",
                "phrase": "link 'hand' (hand_0) is 0.004 m inside obstacle 'box' at t = 0.310 s"}
    plan = dataclasses.replace(plans[verdict], min_distance=-0.004, closest_approach=approach)
    assert plan.in_collision and plan.verdict == "failed"
    assert "collides" in plan.diagnosis and "link 'hand' (hand_0) is 0.004 m inside obstacle 'box'" in plan.diagnosis
    assert "closest approach -0.004 m" in plan.summary()
    data = json.loads(json.dumps(plan.to_dict()))
    assert data["min_distance"] == -0.004 and data["closest_approach"]["pair"] == ["hand_0", "box"]
    assert data["verdict"] == "failed"
    clear = dataclasses.replace(plans[verdict], min_distance=0.003, closest_approach=dict(approach, min_distance=0.003))
    assert not clear.in_collision and clear.verdict == verdict
    assert not plans[verdict].in_collision and plans[verdict].min_distance is None  # no collision constraint

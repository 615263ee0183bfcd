"""The cost of the dynamics formulations (seed 000 §2), module by module of toolkit.cost_study:
counting, chains, lagrange and formulations, study, plots."""

import json

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from toolkit.cost_study import (
    FORMULATIONS,
    SEED_FORMULAS,
    count_operations,
    dalembert_function,
    fit_exponent,
    lagrange_function,
    newton_euler_function,
    plot_cost_study,
    random_chain,
    run_cost_study,
    seed_counts,
    uicker_kahn_function,
)
from toolkit.cost_study.formulations import dalembert_torque
from toolkit.exceptions import ParameterError

# --- counting: the operation counter and the seed's cost table ------------------------


def test_counter_counts_a_hand_made_expression_exactly():
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    p = x * y  # 1 mul
    e = p + ca.sin(x) - 3 * y  # + 1 sin, 1 mul (by the constant 3), 1 add, 1 sub
    e = e * p  # 1 mul, p reused (a DAG node is one operation)
    e = e + x * x  # sq (1 mul) and 1 add
    e = e / (y + 2)  # 1 add, 1 div
    e = -e  # 1 neg
    f = ca.Function("f", [x, y], [e, ca.cos(y)])  # 1 cos
    c = count_operations(f)
    assert c.multiplications == 4
    assert c.additions == 4
    assert c.others == {"sin": 1, "cos": 1, "div": 1, "neg": 1}
    assert c.total == 12
    # 2x is one multiplication (CasADi's OP_TWICE); numbers are not operations
    assert count_operations(ca.Function("g", [x], [2 * x + 1])).to_dict()["multiplications"] == 1
    assert count_operations(ca.Function("h", [x], [ca.SX(5.0)])).total == 0


def test_counter_expands_mx_and_rejects_other_objects():
    x = ca.MX.sym("x", 2)
    f = ca.Function("f", [x], [ca.dot(x, x)])
    c = count_operations(f)
    assert c.multiplications == 2 and c.additions == 1
    with pytest.raises(ParameterError):
        count_operations(ca.SX.sym("z") * 2)


def test_seed_formulas_at_hand_checked_points():
    assert seed_counts("newton_euler", 6) == (792.0, 662.0)
    # 128/3 + 512/3 + 739/3 + 160/3 = 513; 98/3 + 781/6 + 559/3 + 245/6 = 390
    assert seed_counts("lagrange", 1) == pytest.approx((513.0, 390.0))
    # 13/6 + 105/2 + 268/3 + 69 = 213; 4/3 + 44 + 146/3 + 45 = 139
    assert seed_counts("dalembert", 1) == pytest.approx((213.0, 139.0))
    with pytest.raises(ParameterError):
        seed_counts("hamilton", 3)
    assert set(SEED_FORMULAS) == {"lagrange", "dalembert", "newton_euler"}


# --- chains ---------------------------------------------------------------------------


def test_random_chain_is_seeded_and_nested():
    a, b = random_chain(5, seed=3), random_chain(3, seed=3)
    assert a.nv == 5 and b.nv == 3
    for j in range(1, 4):
        assert a.inertias[j].isApprox(b.inertias[j])
        assert a.jointPlacements[j].isApprox(b.jointPlacements[j])
    assert not random_chain(3, seed=4).inertias[2].isApprox(b.inertias[2])
    for j in range(1, 6):
        I = a.inertias[j]
        assert I.mass > 0 and np.all(np.linalg.eigvalsh(I.inertia) > 0)


def test_random_chain_bad_input():
    for n in (0, -1, 2.5, True):
        with pytest.raises(ParameterError):
            random_chain(n)


# --- lagrange and formulations: every formulation gives the same torque ---------------


def _states(model, rng, k=3):
    for _ in range(k):
        yield tuple(rng.uniform(-np.pi, np.pi, model.nv) for _ in range(3))


@pytest.mark.parametrize("n", [1, 2, 3, 4])
def test_all_formulations_give_the_same_torque(n, rng):
    model = random_chain(n, seed=11)
    data = model.createData()
    functions = {name: build(model) for name, (build, _) in FORMULATIONS.items()}
    for q, v, a in _states(model, rng):
        reference = pin.rnea(model, data, q, v, a)
        for name, f in functions.items():
            tau = np.asarray(f(q, v, a), dtype=float).reshape(-1)
            np.testing.assert_allclose(tau, reference, rtol=1e-10, atol=1e-10, err_msg=name)


@pytest.mark.parametrize("name", ["planar", "ur5"])
def test_hand_written_lagrange_matches_pinocchio_on_urdf_robots(name, request, rng):
    """Armature (planar arm), gravity along −y (planar arm), RY/RZ joints (UR5)."""
    robot = request.getfixturevalue(name)
    model, data = robot.model, robot.create_data()
    fs = [lagrange_function(model, "jacobian"), lagrange_function(model, "jtimes"), uicker_kahn_function(model)]
    for q, v, a in _states(model, rng, 2):
        for f in fs:
            np.testing.assert_allclose(np.asarray(f(q, v, a)).reshape(-1), pin.rnea(model, data, q, v, a),
                                       rtol=1e-10, atol=1e-9, err_msg=f.name())


def test_prismatic_joints_in_the_lagrange_forms(rng):
    model = pin.Model()
    parent = model.addJoint(0, pin.JointModelRZ(), pin.SE3.Identity(), "turn")
    model.appendBodyToJoint(parent, pin.Inertia(2.0, np.array([0.1, 0.0, 0.0]), 0.05 * np.eye(3)), pin.SE3.Identity())
    R = pin.utils.rotate("y", 0.4)
    parent = model.addJoint(parent, pin.JointModelPX(), pin.SE3(R, np.array([0.2, 0.0, 0.1])), "slide")
    model.appendBodyToJoint(parent, pin.Inertia(1.5, np.array([0.0, 0.05, 0.0]), 0.02 * np.eye(3)), pin.SE3.Identity())
    data = model.createData()
    for q, v, a in _states(model, rng, 2):
        for f in (lagrange_function(model), uicker_kahn_function(model), dalembert_function(model)):
            np.testing.assert_allclose(np.asarray(f(q, v, a)).reshape(-1), pin.rnea(model, data, q, v, a),
                                       rtol=1e-10, atol=1e-10, err_msg=f.name())


def test_lagrange_rejects_unsupported_models(ur5_free_flyer):
    with pytest.raises(ParameterError):
        lagrange_function(ur5_free_flyer.model)
    with pytest.raises(ParameterError):
        uicker_kahn_function(ur5_free_flyer.model)
    with pytest.raises(ParameterError):
        lagrange_function(random_chain(2), method="symbolic")


def test_dalembert_torque_is_one_equation_for_numbers_and_graphs(rng):
    model = random_chain(3, seed=5)
    data = model.createData()
    q, v, a = (rng.uniform(-1.0, 1.0, 3) for _ in range(3))
    M = pin.crba(model, data, q)
    C = pin.computeCoriolisMatrix(model, data, q, v)
    G = pin.computeGeneralizedGravity(model, data, q)
    np.testing.assert_allclose(dalembert_torque(M, C, G, v, a), pin.rnea(model, data, q, v, a), atol=1e-10)
    np.testing.assert_allclose(np.asarray(dalembert_function(model)(q, v, a)).reshape(-1),
                               dalembert_torque(M, C, G, v, a), atol=1e-10)


def test_newton_euler_is_the_bridge_rnea():
    model = random_chain(3)
    f = newton_euler_function(model)
    assert f.is_a("SXFunction") and f.name_in() == ["q", "v", "a"]


# --- study, result, timing and plots --------------------------------------------------


def test_fit_exponent_recovers_a_power_law():
    ns = np.arange(4, 13)
    assert fit_exponent(ns, 7.0 * ns**3.0) == pytest.approx(3.0)
    assert fit_exponent(ns, 132 * ns) == pytest.approx(1.0)
    with pytest.raises(ParameterError):
        fit_exponent([3], [1.0])


def test_run_cost_study_small(tmp_path):
    result = run_cost_study(max_n=4, seed=2, timing=False)
    assert {r.formulation for r in result.rows} == set(FORMULATIONS)
    assert sorted({r.n for r in result.rows}) == [1, 2, 3, 4]
    assert max(r.max_abs_error for r in result.rows) < 1e-9
    assert result.fit_ns == [2, 3, 4]
    assert set(result.exponents) == set(FORMULATIONS)
    # the seed's goal: Newton-Euler at or below 132 n multiplications and 111 n − 4 additions
    for r in result.rows:
        if r.formulation == "newton_euler":
            assert r.counts.multiplications <= 132 * r.n and r.counts.additions <= 111 * r.n - 4
    # counts after cse never exceed the graph as built
    for r in result.rows:
        assert r.counts.multiplications <= r.raw.multiplications and r.counts.additions <= r.raw.additions
    # Newton-Euler is the cheapest formulation from n = 3 on
    for n in (3, 4):
        ne = result.row("newton_euler", n).counts.total
        assert all(result.row(f, n).counts.total > ne for f in FORMULATIONS if f != "newton_euler")
    last, prev = result.row("newton_euler", 4).counts, result.row("newton_euler", 3).counts
    assert result.marginal["newton_euler"] == {"multiplications": last.multiplications - prev.multiplications,
                                               "additions": last.additions - prev.additions}
    payload = json.loads(json.dumps(result.to_dict()))
    assert len(payload["rows"]) == 4 * len(FORMULATIONS)
    assert payload["seed_formulas"]["newton_euler"]["multiplications"] == "132 n"
    png = plot_cost_study(result, tmp_path / "cost.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(result.table()) == len(result.rows)


def test_run_cost_study_timing_fields():
    result = run_cost_study(max_n=2, formulations=["newton_euler", "lagrange"], timing=True, timing_points=20)
    for r in result.rows:
        assert r.casadi_time_s is not None and r.casadi_time_s > 0
    assert result.row("newton_euler", 2).numeric_time_s > 0
    assert result.row("lagrange", 2).numeric_time_s is None
    assert all(r.compiled_time_s is None for r in result.rows)  # not asked for


def test_run_cost_study_compiled_timing():
    # The JIT-compiled map is checked against the VM inside; graphs too large are skipped.
    result = run_cost_study(max_n=1, formulations=["newton_euler"], timing=True, timing_points=20, compiled=True)
    row = result.row("newton_euler", 1)
    assert row.compiled_time_s > 0 and row.compile_time_s > 0


@pytest.mark.parametrize("kwargs", [{"max_n": 0}, {"max_n": 40}, {"max_n": 3, "formulations": ["hamilton"]},
                                    {"max_n": 3, "formulations": []}, {"max_n": 3, "min_n": 5}])
def test_run_cost_study_bad_input(kwargs):
    with pytest.raises(ParameterError):
        run_cost_study(timing=False, **kwargs)


def test_cli_cost_study(tmp_path, capsys):
    from pinmpc.cli import build_parser

    parser = build_parser()
    out = tmp_path / "cost.json"
    args = parser.parse_args(["cost-study", "--max-n", "3", "--no-timing", "--json", str(out)])
    assert args.func(args) == 0
    text = capsys.readouterr().out
    assert "fitted exponents" in text and "Newton-Euler / seed" in text
    assert json.loads(out.read_text())["max_n"] == 3
    with pytest.raises(SystemExit) as exc:
        parser.parse_args(["cost-study", "--max-n", "0"])
    assert exc.value.code == 2
    args = parser.parse_args(["cost-study", "--max-n", "40"])
    with pytest.raises(ParameterError):
        args.func(args)

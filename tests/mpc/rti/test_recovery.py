"""The RTI's recovery from failed QPs: state jumps, wild measurements, infeasible states.

After a jump of the state the RTI's QP, linearised along the previous plan, is infeasible
although the NLP at the measured state is not: the controller re-linearises at the
measurement and solves that QP with exact-penalty soft state bounds. Each case is run
against the full-NLP NMPC on the same problem and plant (seed arm, N = 10, Δt = 0.1 s,
10 s closed loop, the jump after the 30th period, i.e. at t = 3 s, mid-motion).
"""

from __future__ import annotations

import numpy as np
import pytest

from mpc.control.closed_loop import run_closed_loop
from mpc.exceptions import ProblemError
from mpc.nlp.nmpc import NMPC
from mpc.presets.problems import seed_mpc_problem
from mpc.rti import RTIController, rollout_function
from mpc.transcription.guesses import initial_guess, nlp_layout
from toolkit.integrators import discrete_dynamics
from toolkit.plant import Plant
from toolkit.robot import load_robot

JUMP_STEP = 30
JUMPS = {  # the two jumps of the reliability report; q̇1 stays below v_max = 3π/2
    "q+(3,-3)": np.array([3.0, -3.0, 0.0, 0.0]),
    "qd1+4": np.array([0.0, 0.0, 4.0, 0.0]),
}
#: RTI final error / NMPC final error allowed after a jump. Once recovered, the RTI
#: tracks the NLP's solution (its fixed point is the NLP's KKT point): the ratio is 1.00
#: on both jumps. A factor 2 leaves room for the first-order iterations after the
#: re-linearisation (the error is a few mrad: its tail differs by iteration lag, not by
#: the controller) and is still three orders of magnitude below a failure (8.8, 45.9).
FINAL_ERROR_RATIO = 2.0
#: The large measurement noise of the reliability report: std √10 rad on q, none on q̇.
NOISE_STD = [np.sqrt(10.0)] * 2 + [0.0, 0.0]


class JumpPlant(Plant):
    """A :class:`~toolkit.plant.Plant` whose true state jumps by ``jump`` at the end of
    period ``at`` (the measurement of that instant already sees it)."""

    def __init__(self, *args, jump: np.ndarray, at: int, **kwargs):
        super().__init__(*args, **kwargs)
        self.jump, self.at, self.k = np.asarray(jump, dtype=np.float64), int(at), 0

    def reset(self, x0: np.ndarray) -> np.ndarray:
        self.k = 0
        return super().reset(x0)

    def make_step(self, u: np.ndarray) -> np.ndarray:
        y = super().make_step(u)
        self.k += 1
        if self.k != self.at:
            return y
        self.x = self.x + self.jump
        return self.measure()


@pytest.fixture(scope="module")
def arm():
    return load_robot("planar_2dof")


@pytest.fixture(scope="module")
def problem(arm):
    return seed_mpc_problem(arm)


@pytest.fixture(scope="module")
def rti(problem):
    return RTIController(problem)


@pytest.fixture(scope="module")
def nmpc(problem):
    return NMPC(problem)


def _jump_loop(controller, arm, problem, jump, guard=True):
    return run_closed_loop(controller, JumpPlant(arm, controller.dt, jump=jump, at=JUMP_STEP), problem.x0, 10.0,
                           guard=guard)


def _no_held_torque(result, records) -> None:
    """After every fallback step the torques keep changing, and the shifted previous plan
    (an unsuccessful record) is never applied twice in a row."""
    u = result.u.reshape(len(records), -1)
    for k, rec in enumerate(records):
        if rec.fallback:
            assert np.ptp(u[k:], axis=0).max() > 1.0, f"step {k}: the torque {u[k]} N m is held to the end"
    failed = np.array([not r.success for r in records])
    assert not (failed[1:] & failed[:-1]).any(), "the shifted previous plan was applied twice in a row"


@pytest.mark.parametrize("name", list(JUMPS))
def test_rti_recovers_from_a_state_jump_like_the_nmpc(name, arm, problem, rti, nmpc):
    jump = JUMPS[name]
    reference = _jump_loop(nmpc, arm, problem, jump)
    result = _jump_loop(rti, arm, problem, jump)
    assert result.final_error <= FINAL_ERROR_RATIO * reference.final_error, (result.final_error,
                                                                              reference.final_error)
    rec = rti.records[JUMP_STEP]  # the first measurement after the jump
    assert rec.fallback and rec.success and "re-linearised at the measured state" in rec.status, rec.status
    assert result.step_success.all()
    assert np.abs(result.x[:, 2:]).max() <= problem.v_max[0] + 1e-9  # the jump itself stays below the bound
    _no_held_torque(result, rti.records)


def test_sparse_qp_recovers_from_a_state_jump(arm, problem):
    sparse = RTIController(problem, qp="sparse")
    result = _jump_loop(sparse, arm, problem, JUMPS["qd1+4"])
    assert result.final_error < 0.02, result.final_error  # NMPC: 0.011
    assert sparse.records[JUMP_STEP].fallback and result.step_success.all()


def test_rti_under_large_measurement_noise_stays_bounded(arm, problem, rti, nmpc):
    def loop(controller):
        plant = Plant(arm, controller.dt, noise_std=NOISE_STD, seed=1)
        return run_closed_loop(controller, plant, problem.x0, 10.0)

    result, reference = loop(rti), loop(nmpc)
    # Without recovery the RTI diverged to q1 = 145 rad at 7.8x the velocity bound.
    assert np.abs(result.x[:, 2:]).max() <= problem.v_max[0], np.abs(result.x[:, 2:]).max()
    assert np.abs(result.x[:, :2]).max() < 10.0
    # The final error is the noise's (a few rad for the NMPC too): no worse than the NMPC's, with margin.
    assert result.final_error <= FINAL_ERROR_RATIO * reference.final_error, (result.final_error,
                                                                              reference.final_error)
    assert sum(r.fallback for r in rti.records) > 0  # the noise does make QPs fail ...
    assert result.step_success.all()                 # ... and each is recovered
    _no_held_torque(result, rti.records)


def test_state_outside_the_feasible_set_brakes_with_the_soft_qp(arm, problem, rti):
    # q̇1 = 2 v_max: no torque within 1000 N m brings the next node inside |q̇| <= v_max,
    # so even the re-linearised QP is infeasible (the NLP too: the NMPC ends 11 rad away).
    jump = np.array([0.0, 0.0, 2.0 * problem.v_max[0] - 0.4, 0.0])
    # The RTI's own recovery is the subject: the loop's guard would stop a state this far
    # beyond its bound (mpc/control's test of the guard), so it is off here.
    result = _jump_loop(rti, arm, problem, jump, guard=False)
    first, second = rti.records[JUMP_STEP], rti.records[JUMP_STEP + 1]
    assert first.fallback and not first.success and "shifted previous plan" in first.status  # one sample
    assert second.fallback and second.success and "soft-constrained QP" in second.status
    assert result.final_error < 1.0, result.final_error
    _no_held_torque(result, rti.records)


def test_nothing_changes_when_no_qp_fails(arm, problem, rti):
    plain = RTIController(problem, recovery="none")
    runs = [run_closed_loop(c, Plant(arm, c.dt), problem.x0, 3.0) for c in (rti, plain)]
    assert not any(r.fallback for r in rti.records)
    np.testing.assert_array_equal(runs[0].u, runs[1].u)


def test_recovery_none_holds_the_old_fallback(arm, problem):
    ctrl = RTIController(problem, recovery="none")
    plant = JumpPlant(arm, ctrl.dt, jump=JUMPS["qd1+4"], at=3)
    y = plant.reset(problem.x0)
    for _ in range(5):
        y = plant.make_step(ctrl.make_step(y))
    assert [r.fallback for r in ctrl.records[3:5]] == [True, True]
    assert all("shifted previous plan" in r.status for r in ctrl.records[3:5])


@pytest.mark.parametrize("form", ["condensed", "sparse"])
def test_soft_qp_is_the_hard_qp_when_that_is_feasible(problem, arm, form):
    ctrl = RTIController(problem, qp=form, affine_feedback=False)
    plant = Plant(arm, ctrl.dt)
    y = plant.reset(problem.x0)
    for _ in range(4):  # mid-motion: the velocity bounds are active
        y = plant.make_step(ctrl.make_step(y))
    qp = ctrl.qp
    qp.load()
    d0 = y + np.array([0.05, -0.05, 0.1, 0.0]) - ctrl.w[: ctrl.nx]
    qp.embed(d0)
    qp.clear_warm_start()  # a cold solve: the reference to full accuracy
    assert qp.solve(False)
    hard_x, hard_z = qp.results.x.copy(), qp.results.z.copy()
    assert np.abs(hard_z).max() > 1e-6  # some state bound is active
    assert qp.solve_soft(ctrl.soft_penalty)
    np.testing.assert_allclose(qp.results.x, hard_x, atol=1e-6)
    np.testing.assert_allclose(qp.results.z, hard_z, atol=1e-5)
    assert qp.soft_violation < 1e-6


def test_the_soft_qp_runs_within_its_own_iteration_limits(problem, arm, monkeypatch):
    """The soft QP runs on the failure path: its work is capped by its own limits (not the hard
    QP's 1000 x 200 Newton steps, which took minutes on panda's condensed QP)."""
    import mpc.rti.qp as rti_qp

    ctrl = RTIController(problem, qp="condensed", affine_feedback=False)
    plant = Plant(arm, ctrl.dt)
    y = plant.reset(problem.x0)
    for _ in range(4):
        y = plant.make_step(ctrl.make_step(y))
    qp = ctrl.qp
    qp.load()
    qp.embed(y + np.array([0.5, -0.5, 3.0, 0.0]) - ctrl.w[: ctrl.nx])
    assert qp.solve_soft(ctrl.soft_penalty)  # within the default limits
    monkeypatch.setattr(rti_qp, "SOFT_QP_MAX_ITERATIONS", 1)
    monkeypatch.setattr(rti_qp, "SOFT_QP_MAX_INNER_ITERATIONS", 2)
    assert not qp.solve_soft(ctrl.soft_penalty)
    assert 1 <= qp.iterations <= 2 and "MAX_ITER" in str(qp.status)


def test_rollout_is_the_problems_discrete_dynamics(problem):
    F = discrete_dynamics(problem.model.f, problem.integrator, problem.substeps)
    rollout = rollout_function(problem)
    rng = np.random.default_rng(0)
    w = initial_guess(problem, "interpolation", problem.x0)
    X, U, _ = nlp_layout(problem).unpack(w)
    U = rng.uniform(-1.0, 1.0, U.shape)
    w = nlp_layout(problem).pack(X, U, None)
    got = np.array(rollout(w, problem.parameters())).T
    x = X[0]
    for k in range(problem.steps):
        x = np.array(F(x, problem.u_max * U[k], problem.dt)).reshape(-1)
        np.testing.assert_allclose(got[k], x, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("kwargs, match", [
    ({"recovery": "pray"}, "unknown recovery"),
    ({"soft_penalty": 0.0}, "soft_penalty"),
    ({"soft_penalty": float("nan")}, "soft_penalty"),
])
def test_bad_recovery_options_are_named(problem, kwargs, match):
    with pytest.raises(ProblemError, match=match):
        RTIController(problem, **kwargs)

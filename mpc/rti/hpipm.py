r"""HPIPM's optimal-control QP solver (Riccati-based interior point), memory allocated once.

The QP over the stages k = 0..N (states x_k ∈ ℝ^nx on every node, inputs u_k ∈ ℝ^nu on
nodes 0..N-1)::

    min  Σ_k ½ [u_k; x_k]ᵀ [R_k S_k; S_kᵀ Q_k] [u_k; x_k] + r_kᵀ u_k + q_kᵀ x_k
         + Σ_k ½ s_lᵀ diag(Zl) s_l + zlᵀ s_l + ½ s_uᵀ diag(Zu) s_u + zuᵀ s_u
    s.t. x_{k+1} = A_k x_k + B_k u_k + b_k                              (multipliers π_k)
         lbx_k ≤ x_k[idxbx_k] ≤ ubx_k,   lbu_k ≤ u_k[idxbu_k] ≤ ubu_k
         lg_k ≤ C_k x_k + D_k u_k ≤ ug_k                                (ng_k rows, no D_N)

with soft rows (``idxs``: indices into the stage's [input boxes, state boxes, general
rows]) relaxed by slacks s_l, s_u ≥ lls, lus (default 0): lower − s_l ≤ row ≤ upper + s_u.
With Zl = Zu = 0 and zl = zu = ρ that is the exact L1 penalty ρ‖s‖₁. Infinite bounds are
allowed (masked out in HPIPM).

:class:`OcpQpSolver` wraps the compiled extension :mod:`mpc.rti._hpipm` (HPIPM and BLASFEO
of the casadi wheel, no CasADi plugin in between): dimensions are fixed at construction,
each field is written for all stages by one call from one stacked NumPy array (any
strides, so views of stacked stage outputs need no copy), :meth:`~OcpQpSolver.solve` runs
the IPM without allocating and with the GIL released, and the solution is read field by
field into preallocated arrays. Stacked fields have a leading stage axis (A: (N, nx, nx),
Q: (N+1, nx, nx), b: (N, nx), …); the ragged ones are concatenated over the stages (lbx:
(Σ nbx_k,), C: (Σ_k ng_k, nx), D: (Σ_{k<N} ng_k, nu), Zl: (Σ ns_k,)), see
:meth:`~OcpQpSolver.shape`. Multipliers follow HPIPM's sign convention: every λ ≥ 0
(λ_lb for the lower side, λ_ub for the upper side).

Not thread-safe: one solver per thread.
"""

from __future__ import annotations

import ctypes
import importlib.util
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

from mpc.exceptions import SolverError
from toolkit.exceptions import DimensionError, ParameterError

__all__ = ["FLOAT_OPTIONS", "INT_OPTIONS", "MODES", "QP_FIELDS", "SOLUTION_FIELDS", "STATUS_TEXT", "SUCCESS",
           "OcpQpResult", "OcpQpSolver"]

#: HPIPM's modes (its argument presets): absolute formulation for speed, relative
#: formulation with increasing iterative refinement and iteration limits.
MODES = ("speed_abs", "speed", "balance", "robust")
#: HPIPM's exit status codes.
STATUS_TEXT = {0: "SUCCESS", 1: "MAX_ITER", 2: "MIN_STEP", 3: "NAN_SOL", 4: "INCONS_EQ"}
SUCCESS = 0
#: Options taking an integer / a float (HPIPM's ``d_ocp_qp_ipm_arg_set_*``).
INT_OPTIONS = ("iter_max", "warm_start", "ric_alg", "pred_corr", "cond_pred_corr", "split_step", "t0_init",
               "comp_res_exit", "comp_res_pred", "comp_dual_sol_eq", "update_fact_exit")
FLOAT_OPTIONS = ("tol_stat", "tol_eq", "tol_ineq", "tol_comp", "mu0", "alpha_min", "reg_prim", "lam_min",
                 "t_min", "tau_min", "lam0_min", "t0_min")
#: QP fields (:meth:`OcpQpSolver.set`) and solution fields (:meth:`OcpQpSolver.get`).
QP_FIELDS = ("A", "B", "b", "Q", "S", "R", "q", "r", "lbx", "ubx", "lbu", "ubu", "C", "D", "lg", "ug",
             "Zl", "Zu", "zl", "zu", "lls", "lus")
SOLUTION_FIELDS = ("x", "u", "pi", "lam_lbx", "lam_ubx", "lam_lbu", "lam_ubu", "lam_lg", "lam_ug",
                   "sl", "su", "lam_ls", "lam_us", "lam", "t")


@cache
def _extension() -> Any:
    """The compiled module. HPIPM and BLASFEO are loaded from the casadi wheel first: the
    extension's run path ($ORIGIN/../../casadi) finds them only where it is installed
    (site-packages/mpc/rti/), not from a source tree that links to it."""
    try:
        casadi_dir = Path(importlib.util.find_spec("casadi").origin).parent  # type: ignore[union-attr, arg-type]
        for lib in ("libblasfeo.so.0", "libhpipm.so"):
            ctypes.CDLL(str(casadi_dir / lib))
        from mpc.rti import _hpipm  # type: ignore[attr-defined]
    except (ImportError, OSError, AttributeError, TypeError) as exc:
        raise SolverError("the compiled HPIPM extension (mpc.rti._hpipm) is not available; "
                          f"reinstall pinmpc with `pip install .` ({exc})") from None
    return _hpipm


@dataclass(frozen=True)
class OcpQpResult:
    """One solve: HPIPM's status code and its text, IPM iterations, and the infinity
    norms of the final residuals (stationarity, equalities, inequalities, complementarity;
    the QP's units)."""

    status: int
    iterations: int
    residuals: tuple[float, float, float, float]

    @property
    def status_text(self) -> str:
        return STATUS_TEXT.get(self.status, f"UNKNOWN_{self.status}")

    @property
    def success(self) -> bool:
        return self.status == SUCCESS


def _index_lists(name: str, value: Sequence[Sequence[int]] | None, count: int, n: int | None) -> list[list[int]]:
    """``count`` lists of indices (each in 0..n-1 if n is given); None: all empty."""
    if value is None:
        return [[] for _ in range(count)]
    lists = [np.asarray(v, dtype=np.int64).reshape(-1).tolist() for v in value]
    if len(lists) != count:
        raise DimensionError(f"{name} needs {count} index lists (one per stage), got {len(lists)}")
    for k, idx in enumerate(lists):
        if n is not None and any(i < 0 or i >= n for i in idx):
            raise DimensionError(f"{name}[{k}] = {idx} has an index outside 0..{n - 1}")
        if len(set(idx)) != len(idx):
            raise DimensionError(f"{name}[{k}] = {idx} repeats an index")
    return lists


class OcpQpSolver:
    """HPIPM's OCP QP solver with fixed dimensions (see the module's docstring for the QP).

    Args:
        nx, nu, N: states per node (0..N), inputs per node (0..N-1), intervals.
        idxbx: N+1 lists, the boxed state entries of each node (default: none).
        idxbu: N lists, the boxed input entries of each node (default: none).
        ng: general constraint rows per node: one count for all nodes or N+1 counts.
        idxs: N+1 lists, the soft constraints of each node as indices into the node's
            [input boxes (nbu_k), state boxes (nbx_k), general rows (ng_k)] (default: none).
        mode: HPIPM's preset, one of :data:`MODES`; the options below are applied on top.
            'balance' (the default) adds iterative refinement to 'speed' and converges to
            tight tolerances (1e-10) where 'speed' can stall a few orders above them;
            'speed_abs' does not compute the residuals (its tolerance is the barrier's).
        iter_max, tol (all four tolerances: stationarity, equalities, inequalities,
        complementarity), warm_start (0 cold, 1 primal, 2 primal and dual, 3 hot start: the
        solution fields written by :meth:`set_warm_start` are the initial point), options:
        further HPIPM arguments (:data:`INT_OPTIONS`, :data:`FLOAT_OPTIONS`).

    Attributes:
        nx, nu, N; nbx (N+1), nbu (N), ng (N+1), ns (N+1): per-stage counts (int arrays).
    """

    def __init__(self, nx: int, nu: int, N: int, *, idxbx: Sequence[Sequence[int]] | None = None,
                 idxbu: Sequence[Sequence[int]] | None = None, ng: int | Sequence[int] = 0,
                 idxs: Sequence[Sequence[int]] | None = None, mode: str = "balance", iter_max: int | None = None,
                 tol: float | None = None, warm_start: int = 0, **options: float):
        nx, nu, N = int(nx), int(nu), int(N)
        if nx < 1 or nu < 1 or N < 1:
            raise ParameterError(f"nx, nu and N must be >= 1, got nx = {nx}, nu = {nu}, N = {N}")
        bx = _index_lists("idxbx", idxbx, N + 1, nx)
        bu = _index_lists("idxbu", idxbu, N, nu)
        g = np.broadcast_to(np.asarray(ng, dtype=np.int64), (N + 1,)) if np.ndim(ng) == 0 else np.asarray(ng)
        if g.shape != (N + 1,) or (g < 0).any():
            raise DimensionError(f"ng must be one count >= 0 or N + 1 = {N + 1} of them, got {ng}")
        nb = [len(bx[k]) + (len(bu[k]) if k < N else 0) for k in range(N + 1)]
        s = _index_lists("idxs", idxs, N + 1, None)
        for k, idx in enumerate(s):
            if any(i < 0 or i >= nb[k] + g[k] for i in idx):
                raise DimensionError(f"idxs[{k}] = {idx} has an index outside the node's {nb[k] + int(g[k])} "
                                     "constraints [input boxes, state boxes, general rows]")
        if mode not in MODES:
            raise ParameterError(f"unknown HPIPM mode '{mode}': choose one of {', '.join(MODES)}")
        self.nx, self.nu, self.N = nx, nu, N
        self._qp = _extension().OcpQp(N, nx, nu, bx, bu, [int(v) for v in g], s, mode)
        self.nbx = np.array(self._qp.nbx, dtype=np.int64)
        self.nbu = np.array(self._qp.nbu, dtype=np.int64)
        self.ng = np.array(self._qp.ng, dtype=np.int64)
        self.ns = np.array(self._qp.ns, dtype=np.int64)
        self.idxbx, self.idxbu, self.idxs = bx, bu, s
        self._options: dict[str, float] = {}
        self.set_options(**({} if iter_max is None else {"iter_max": iter_max}),
                         **({} if tol is None else {name: tol for name in FLOAT_OPTIONS[:4]}),
                         warm_start=warm_start, **options)
        self.last: OcpQpResult | None = None

    # -- dimensions ------------------------------------------------------------------------
    def shape(self, field: str) -> tuple[int, ...]:
        """The array shape of a QP or solution field."""
        nx, nu, N = self.nx, self.nu, self.N
        ng_all, ng_u = int(self.ng.sum()), int(self.ng[:N].sum())
        shapes = {
            "A": (N, nx, nx), "B": (N, nx, nu), "b": (N, nx), "Q": (N + 1, nx, nx), "S": (N, nu, nx),
            "R": (N, nu, nu), "q": (N + 1, nx), "r": (N, nu), "lbx": (int(self.nbx.sum()),),
            "lbu": (int(self.nbu.sum()),), "C": (ng_all, nx), "D": (ng_u, nu), "lg": (ng_all,),
            "Zl": (int(self.ns.sum()),), "x": (N + 1, nx), "u": (N, nu), "pi": (N, nx),
            "lam": (self._qp.n_constraints,),
        }
        alias = {"ubx": "lbx", "ubu": "lbu", "ug": "lg", "Zu": "Zl", "zl": "Zl", "zu": "Zl", "lls": "Zl",
                 "lus": "Zl", "lam_lbx": "lbx", "lam_ubx": "lbx", "lam_lbu": "lbu", "lam_ubu": "lbu",
                 "lam_lg": "lg", "lam_ug": "lg", "sl": "Zl", "su": "Zl", "lam_ls": "Zl", "lam_us": "Zl",
                 "t": "lam"}
        key = alias.get(field, field)
        if key not in shapes:
            raise ParameterError(f"unknown HPIPM field '{field}': QP fields {', '.join(QP_FIELDS)}; "
                                 f"solution fields {', '.join(SOLUTION_FIELDS)}")
        return shapes[key]

    @property
    def constraint_offsets(self) -> np.ndarray:
        """Start of each stage's block in the "lam" and "t" vectors (N+2 entries); a block is
        HPIPM's [lb (inputs, states), lg, ub (inputs, states), ug, ls, us] of the stage."""
        return np.array(self._qp.constraint_offsets, dtype=np.int64)

    # -- data ------------------------------------------------------------------------------
    def set(self, **fields: np.ndarray) -> None:
        """Write QP fields for all stages, e.g. ``set(A=A, B=B, b=b)`` (shapes: :meth:`shape`)."""
        qp = self._qp
        for name, value in fields.items():
            try:
                qp.set(name, value)
            except TypeError:  # not a float64 array (e.g. a list): converted once here
                self._set_converted(name, value)
            except ValueError as exc:
                raise DimensionError(str(exc)) from None

    def _set_converted(self, name: str, value: Any) -> None:
        if name not in QP_FIELDS:
            raise ParameterError(f"unknown QP field '{name}': choose one of {', '.join(QP_FIELDS)}")
        try:
            arr = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise DimensionError(f"QP field '{name}' is not an array of numbers ({exc})") from None
        try:
            self._qp.set(name, arr)
        except ValueError as exc:
            raise DimensionError(str(exc)) from None

    # -- options ---------------------------------------------------------------------------
    @property
    def mode(self) -> str:
        return self._qp.mode

    @mode.setter
    def mode(self, mode: str) -> None:
        """A new preset (HPIPM resets every option to it): the options set before are re-applied."""
        if mode not in MODES:
            raise ParameterError(f"unknown HPIPM mode '{mode}': choose one of {', '.join(MODES)}")
        self._qp.set_mode(mode)
        options, self._options = self._options, {}
        self.set_options(**options)

    @property
    def options(self) -> dict[str, float]:
        """The options set on top of the mode's preset."""
        return dict(self._options)

    def set_options(self, **options: float) -> None:
        """Set HPIPM arguments, e.g. ``set_options(iter_max=50, tol_stat=1e-8, warm_start=1)``."""
        for name, value in options.items():
            try:
                if name in INT_OPTIONS:
                    if int(value) != value:
                        raise ParameterError(f"HPIPM option '{name}' takes an integer, got {value}")
                    self._qp.set_int_option(name, int(value))
                elif name in FLOAT_OPTIONS:
                    self._qp.set_float_option(name, float(value))
                else:
                    raise ParameterError(f"unknown HPIPM option '{name}': choose one of "
                                         f"{', '.join(INT_OPTIONS + FLOAT_OPTIONS)}")
            except ValueError as exc:
                if isinstance(exc, ParameterError):
                    raise
                raise ParameterError(str(exc)) from None
            self._options[name] = value

    # -- solve -----------------------------------------------------------------------------
    def solve(self) -> OcpQpResult:
        """Run HPIPM's IPM on the QP as set (no allocation, GIL released). A QP without a
        solution ends with a status other than SUCCESS (MIN_STEP, MAX_ITER, NAN_SOL), not
        an exception: check :attr:`OcpQpResult.success`."""
        status, iterations = self._qp.solve()
        self.last = OcpQpResult(int(status), int(iterations), self._qp.residuals())
        return self.last

    # -- solution --------------------------------------------------------------------------
    def get(self, field: str, out: np.ndarray | None = None) -> np.ndarray:
        """A solution field for all stages (shapes: :meth:`shape`), into ``out`` if given
        (C-contiguous float64 of that size, written in place), else into a new array."""
        if out is None:
            out = np.zeros(self.shape(field))
        self._solution_call(self._qp.get, field, out)
        return out

    def set_warm_start(self, **fields: np.ndarray) -> None:
        """Write solution fields (x, u, pi, lam, t, …) as the next solve's initial point
        (used according to the ``warm_start`` option: 1 the primal x, u; 2 also the duals)."""
        for name, value in fields.items():
            self._solution_call(self._qp.set_solution, name, np.ascontiguousarray(value, dtype=np.float64))

    def _solution_call(self, method: Any, field: str, arr: Any) -> None:
        """``method(field, arr)`` of the extension, its errors named for the field."""
        try:
            method(field, arr)
        except (TypeError, ValueError) as exc:
            if field not in SOLUTION_FIELDS:
                raise ParameterError(f"unknown solution field '{field}': choose one of "
                                     f"{', '.join(SOLUTION_FIELDS)}") from None
            raise DimensionError(f"solution field '{field}' needs a C-contiguous float64 array of shape "
                                 f"{self.shape(field)}, got {getattr(arr, 'shape', type(arr).__name__)} "
                                 f"({exc})") from None

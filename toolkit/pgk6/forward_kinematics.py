"""Forward kinematics of the 6-PGK: the platform pose from slider positions, by Newton's
method on the closed-form IK (:mod:`.kinematics`)."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..exceptions import ParameterError, PinmpcError
from ..validation import as_vector
from .kinematics import PlatformKinematics, WorkspaceError

__all__ = ["FKResult", "NewtonForwardKinematics"]


@dataclass
class FKResult:
    """Forward kinematics by Newton's method.

    Attributes:
        q_p: platform pose (m, rad), (6,).
        converged: ‖IK(q_p) − q_a‖_∞ ≤ tol reached.
        iterations: Newton iterations taken.
        residual: ‖IK(q_p) − q_a‖_∞ at the end (m).
        condition_number: cond(J_a) at q_p.
        message: why it stopped.
    """

    q_p: np.ndarray
    converged: bool
    iterations: int
    residual: float
    condition_number: float
    message: str

    def to_dict(self) -> dict[str, Any]:
        return {"q_p": self.q_p.tolist(), "converged": self.converged, "iterations": self.iterations,
                "residual_m": self.residual, "condition_number": self.condition_number, "message": self.message}


class NewtonForwardKinematics(PlatformKinematics):
    """Newton's forward kinematics of :class:`~.model.PGK6` (a mixin). ``home`` is the
    default initial guess."""

    home: np.ndarray

    def fk(self, q_a: Any, q_p0: Any = None, *, tol: float = 1e-12, max_iter: int = 50,
           raise_on_failure: bool = False) -> FKResult:
        r"""Platform pose from slider positions: Newton on IK(q_p) = q_a.

        q_p ← q_p − λ J_a⁻¹ (IK(q_p) − q_a), λ halved until the residual decreases and
        every rod reaches its rail. Starts from ``q_p0`` (default: home). The result says
        whether it converged; ``raise_on_failure`` turns a failure into a PinmpcError.
        """
        q_a = as_vector(q_a, 6, "q_a")
        for i, leg in enumerate(self.legs):
            lo, hi = leg.stroke
            if not lo - 1e-12 <= q_a[i] <= hi + 1e-12:
                raise WorkspaceError(f"q_a[{i}] = {q_a[i]:.4g} m is outside the stroke [{lo:g}, {hi:g}] m of {leg.name}")
        if not (np.isfinite(tol) and tol > 0):
            raise ParameterError(f"tol must be positive, got {tol}")
        if not isinstance(max_iter, (int, np.integer)) or max_iter < 1:
            raise ParameterError(f"max_iter must be a positive integer, got {max_iter!r}")
        x = self.home.copy() if q_p0 is None else self._pose(q_p0, "q_p0").copy()

        def residual(pose: np.ndarray) -> tuple[np.ndarray | None, float]:
            s, margin, _ = (np.array(v).reshape(-1) for v in self._ik_fn(pose))
            if np.any(margin <= 0):
                return None, np.inf
            r = s - q_a
            return r, float(np.max(np.abs(r)))

        r, err = residual(x)
        if r is None:
            raise WorkspaceError(f"q_p0 = {x.tolist()} is outside the workspace (a rod cannot reach its rail)")
        message, k = "converged", 0
        while err > tol:
            if k >= max_iter:
                message = f"no convergence in {max_iter} iterations"
                break
            J = self.actuator_jacobian(x, warn=False)
            try:
                dx = np.linalg.solve(J, r)
            except np.linalg.LinAlgError:
                message = "singular actuator Jacobian"
                break
            lam, accepted = 1.0, False
            while lam > 1e-6:
                x_new = x - lam * dx
                r_new, err_new = residual(x_new)
                if r_new is not None and err_new < err:
                    x, r, err, accepted = x_new, r_new, err_new, True
                    break
                lam *= 0.5
            k += 1
            if not accepted:
                message = "line search failed (no decrease of the residual)"
                break
        cond = self.condition_number(x)
        result = FKResult(q_p=x, converged=err <= tol, iterations=k, residual=err, condition_number=cond,
                          message=message if err > tol else "converged")
        if not result.converged:
            # Logged under the assembled model's module, where users look for it.
            logging.getLogger(type(self).__module__).warning("pgk6 forward kinematics: %s (residual %.2e m)",
                                                             result.message, err)
            if raise_on_failure:
                raise PinmpcError(f"forward kinematics from q_a = {q_a.tolist()} failed: {result.message} "
                                  f"(residual {err:.2e} m after {k} iterations)")
        return result

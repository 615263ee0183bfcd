"""Symbolic dynamics: Pinocchio's algorithms as CasADi Functions, through the compiled bridge.

The bridge (``toolkit._bridge``, C++) rebuilds the model from ``Model.saveToString()``,
casts it to ``casadi::SX``, runs Pinocchio's own templated algorithm and returns the
serialized ``casadi.Function``. Functions are cached per model content, so asking again
costs a dictionary look-up, and a changed model (e.g. new inertias) gets new functions.
"""

from __future__ import annotations

import hashlib
import logging
import os
import re
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np
import pinocchio as pin

from .exceptions import BridgeError, ParameterError
from .validation import check_count

__all__ = ["C_BYTES_PER_INSTRUCTION", "INSTRUCTIONS_PER_COUPLED_PAIR", "MAX_DERIVATIVE_INSTRUCTIONS", "REFERENCE_FRAMES",
           "PointConstraint", "SymbolicDynamics", "casadi_name", "coupled_pairs", "jit_compiled", "symbolic_dynamics"]

logger = logging.getLogger(__name__)

#: The analytic derivatives of ABA and RNEA grow with the pairs of joints that move each
#: other (:func:`coupled_pairs`): about this many instructions per pair (a chain of links
#: is the worst case, a branching robot the best).
INSTRUCTIONS_PER_COUPLED_PAIR = 500
#: Largest analytic derivatives generated (estimated instructions; talos' 38 joints, free
#: flyer included: two thirds of it): beyond it the graph, its C (tens of megabytes, minutes
#: of gcc) and every NLP iteration, which evaluates it at every interval and substep, are
#: out of proportion.
MAX_DERIVATIVE_INSTRUCTIONS = 300_000
#: Generated C per instruction (bytes), for the estimates in messages.
C_BYTES_PER_INSTRUCTION = 24.0
#: The algorithms whose graph grows with the coupled pairs.
_DERIVATIVES = ("aba_derivatives", "rnea_derivatives")


def coupled_pairs(model: pin.Model) -> int:
    """The pairs (i, j), i <= j, of velocity coordinates one of which moves the other's body:
    the nonzeros of the lower triangle of M(q), n (n + 1) / 2 for a chain of n joints."""
    total = 0
    for j in range(1, model.njoints):
        depth, k = 0, j
        while k > 0:
            depth += model.nvs[k]
            k = model.parents[k]
        total += model.nvs[j] * depth
    return total

REFERENCE_FRAMES = {
    "world": 0,
    "local": 1,
    "local_world_aligned": 2,
}


def _bridge_module():
    try:
        from . import _bridge  # type: ignore[attr-defined]
    except ImportError as exc:
        raise BridgeError(
            "the compiled CasADi-Pinocchio bridge (toolkit._bridge) is not available; "
            f"reinstall pinmpc with `pip install .` ({exc})"
        ) from None
    return _bridge


def casadi_name(name: str) -> str:
    """Turn a frame or joint name into a valid CasADi identifier."""
    clean = re.sub(r"\W", "_", name)
    return clean if re.match(r"[A-Za-z]", clean) else f"f_{clean}"


@dataclass(frozen=True)
class PointConstraint:
    """A 3-D point loop closure: a point on joint1's body must coincide with one on joint2's.

    Placements are the constraint frames in each joint's frame (``pin.SE3``).
    """

    joint1: int
    placement1: pin.SE3
    joint2: int
    placement2: pin.SE3

    def as_bridge_tuple(self) -> tuple[int, list[float], int, list[float]]:
        def flat(m: pin.SE3) -> list[float]:
            return list(np.asarray(m.rotation).reshape(-1)) + list(np.asarray(m.translation))

        return (int(self.joint1), flat(self.placement1), int(self.joint2), flat(self.placement2))


class SymbolicDynamics:
    """CasADi Functions of one Pinocchio model, generated on demand and cached.

    Every function has named inputs and outputs, e.g. ``crba(q) -> M``,
    ``rnea(q, v, a) -> tau``, ``aba(q, v, tau) -> a``.
    """

    def __init__(self, model: pin.Model, serialized: str, key: str):
        self.nq = model.nq
        self.nv = model.nv
        self.njoints = model.njoints
        self.coupled_pairs = coupled_pairs(model)
        self._frames = [f.name for f in model.frames]
        self._serialized = serialized
        self.key = key
        self._functions: dict[tuple, ca.Function] = {}
        self._lock = threading.Lock()
        self.generation_time_s: dict[str, float] = {}

    def _get(self, key: tuple, generate: Callable[[], str]) -> ca.Function:
        with self._lock:
            f = self._functions.get(key)
            if f is None:
                start = time.perf_counter()
                try:
                    f = ca.Function.deserialize(generate())
                except (RuntimeError, ValueError, IndexError) as exc:
                    raise BridgeError(f"bridge failed to generate {key[0]}: {exc}") from None
                self.generation_time_s[":".join(map(str, key))] = time.perf_counter() - start
                logger.debug("generated %s in %.3f s", key, time.perf_counter() - start)
                self._functions[key] = f
            return f

    def _simple(self, algorithm: str) -> ca.Function:
        bridge = _bridge_module()
        generate = getattr(bridge, algorithm, None)
        if generate is None:
            raise BridgeError(f"the compiled bridge (toolkit._bridge) has no '{algorithm}': it is older than this "
                              "pinmpc; rebuild it (`make install`, or `pip install .`)")
        if algorithm in _DERIVATIVES and (algorithm,) not in self._functions:
            size = INSTRUCTIONS_PER_COUPLED_PAIR * self.coupled_pairs
            check_count(size, MAX_DERIVATIVE_INSTRUCTIONS, f"{algorithm} of this {self.nv}-joint model "
                        f"({self.coupled_pairs} coupled joint pairs in M(q)) in instructions of C",
                        bytes_each=C_BYTES_PER_INSTRUCTION, advice="fewer moving joints (lock some: pinmpc "
                        "--lock-joints, load_robot(..., locked_joints=...)); a chain's derivatives grow with its square")
            logger.info("generating %s of a %d-joint model (about %.2g instructions)", algorithm, self.nv, size)
        return self._get((algorithm,), lambda: generate(self._serialized))

    def rnea(self) -> ca.Function:
        """Inverse dynamics ``rnea(q, v, a) -> tau`` (N m / N)."""
        return self._simple("rnea")

    def crba(self) -> ca.Function:
        """Joint-space inertia matrix ``crba(q) -> M`` (full, symmetric)."""
        return self._simple("crba")

    def aba(self) -> ca.Function:
        """Forward dynamics ``aba(q, v, tau) -> a``."""
        return self._simple("aba")

    def aba_derivatives(self) -> ca.Function:
        """Pinocchio's analytic derivatives of ABA, ``aba_derivatives(q, v, tau) -> (a, da_dq,
        da_dv, da_dtau)`` with ∂a/∂τ = M⁻¹ (``computeABADerivatives``): a graph several times
        smaller than CasADi's AD through :meth:`aba`."""
        return self._simple("aba_derivatives")

    def rnea_derivatives(self) -> ca.Function:
        """Pinocchio's analytic derivatives of RNEA, ``rnea_derivatives(q, v, a) -> (tau,
        dtau_dq, dtau_dv, dtau_da)`` with ∂τ/∂a = M (``computeRNEADerivatives``)."""
        return self._simple("rnea_derivatives")

    def gravity(self) -> ca.Function:
        """Generalized gravity ``gravity(q) -> g``."""
        return self._simple("gravity")

    def nle(self) -> ca.Function:
        """Nonlinear effects ``nle(q, v) -> h = C(q, v) v + g(q)``."""
        return self._simple("nle")

    def coriolis(self) -> ca.Function:
        """Coriolis matrix ``coriolis(q, v) -> C`` (Pinocchio's, with Ṁ - 2C skew)."""
        return self._simple("coriolis")

    def integrate(self) -> ca.Function:
        """Configuration update ``integrate(q, v) -> q ⊕ v``."""
        return self._simple("integrate")

    def difference(self) -> ca.Function:
        """Tangent difference ``difference(q0, q1) -> q1 ⊖ q0``."""
        return self._simple("difference")

    def center_of_mass(self) -> ca.Function:
        """Centre of mass in the world frame ``center_of_mass(q) -> com`` (m)."""
        return self._simple("center_of_mass")

    def _frame_index(self, frame: int | str) -> int:
        if isinstance(frame, str):
            if frame not in self._frames:
                raise ParameterError(f"unknown frame '{frame}'")
            return self._frames.index(frame)
        if not 0 <= int(frame) < len(self._frames):
            raise ParameterError(f"frame index {frame} out of range [0, {len(self._frames)})")
        return int(frame)

    def frame_placement(self, frame: int | str) -> ca.Function:
        """World placement of a frame ``(q) -> (translation, rotation)``."""
        fid = self._frame_index(frame)
        name = casadi_name(f"placement_{self._frames[fid]}")
        bridge = _bridge_module()
        return self._get(("frame_placement", fid), lambda: bridge.frame_placement(self._serialized, fid, name))

    def frame_jacobian(self, frame: int | str, reference: str = "local_world_aligned") -> ca.Function:
        """Frame Jacobian ``(q) -> J`` (6 x nv, linear rows first) in ``reference``."""
        fid = self._frame_index(frame)
        if reference not in REFERENCE_FRAMES:
            raise ParameterError(f"reference must be one of {sorted(REFERENCE_FRAMES)}, got '{reference}'")
        ref = REFERENCE_FRAMES[reference]
        name = casadi_name(f"jacobian_{self._frames[fid]}_{reference}")
        bridge = _bridge_module()
        return self._get(
            ("frame_jacobian", fid, ref), lambda: bridge.frame_jacobian(self._serialized, fid, ref, name)
        )

    def constraint_dynamics(
        self,
        constraints: Sequence[PointConstraint],
        baumgarte_kp: float = 0.0,
        baumgarte_kd: float = 0.0,
    ) -> ca.Function:
        """Constrained forward dynamics ``(q, v, tau) -> (a, lambda)`` for 3-D point constraints.

        Pinocchio's ``constraintDynamics``: min ‖a − a_free‖_M s.t. J a + γ = −Baumgarte terms.
        """
        if not constraints:
            raise ParameterError("constraint_dynamics needs at least one PointConstraint")
        for c in constraints:
            for j in (c.joint1, c.joint2):
                if not 0 <= int(j) < self.njoints:
                    raise ParameterError(f"constraint joint index {j} out of range [0, {self.njoints})")
        tuples = [c.as_bridge_tuple() for c in constraints]
        key = ("constraint_dynamics", repr(tuples), float(baumgarte_kp), float(baumgarte_kd))
        bridge = _bridge_module()
        return self._get(
            key,
            lambda: bridge.constraint_dynamics(self._serialized, tuples, float(baumgarte_kp), float(baumgarte_kd)),
        )


_CACHE: dict[str, SymbolicDynamics] = {}
_CACHE_LOCK = threading.Lock()


def symbolic_dynamics(model: pin.Model) -> SymbolicDynamics:
    """The (cached) symbolic functions of ``model``; keyed by the model's full content."""
    serialized = model.saveToString()
    key = hashlib.sha256(serialized.encode()).hexdigest()
    with _CACHE_LOCK:
        sym = _CACHE.get(key)
        if sym is None:
            sym = SymbolicDynamics(model, serialized, key)
            _CACHE[key] = sym
        return sym


def jit_compiled(f: ca.Function, directory: str, flags: Sequence[str] = ("-O2",)) -> ca.Function:
    """``f`` compiled to C by gcc and loaded back (``casadi.external``), same inputs and outputs.

    ``directory`` holds the source and the library (it must exist; the loaded library
    stays in memory after it is removed). gcc runs in its own process group
    (:func:`toolkit.compiler.run_compiler`), so Ctrl-C stops it at once: CasADi's own JIT
    runs it through ``system()``, which swallows the first Ctrl-C.
    """
    from .compiler import run_compiler

    name = f"{f.name()}_jit"
    folder = Path(directory)
    c_file, so_file = folder / f"{name}.c", folder / f"{name}.so"
    ins = f.sx_in() if f.is_a("SXFunction") else f.mx_in()
    g = ca.Function(name, ins, f.call(ins), f.name_in(), f.name_out())
    gen = ca.CodeGenerator(c_file.name, {"with_header": False})
    gen.add(g)
    c_file.write_text(gen.dump())
    cc = os.environ.get("CC", "gcc")
    proc = run_compiler([cc, *flags, "-fPIC", "-shared", str(c_file), "-o", str(so_file), "-lm"])
    if proc.returncode != 0:
        raise ParameterError(f"{cc} failed on {c_file.name}: {(proc.stderr or '').strip().splitlines()[-1:]}")
    return ca.external(name, str(so_file))

"""The C of a compiled library: translation units, their -O levels, the record of a build.

:func:`generated_units` turns CasADi functions into one C source, or into at most
:data:`toolkit.compiler.MAX_JOBS` translation units that :func:`mpc.codegen.build.compile_shared_object`
compiles at once; a large SX function that several of them call (a robot's ABA
derivatives in the RTI's sensitivities) is compiled in one unit only and called from the
others by its exported name. :func:`optimisation_flag` picks gcc's -O level per unit from
its largest function. :class:`BuildEvent` is what a build says about itself to the
progress display (``pinmpc``'s stderr).
"""

from __future__ import annotations

import itertools
import re
from collections.abc import Sequence
from dataclasses import dataclass

import casadi as ca

from mpc.exceptions import SolverError
from toolkit.compiler import MAX_JOBS

__all__ = ["O2_MAX_FUNCTION_BYTES", "SHARED_MIN_INSTRUCTIONS", "SPLIT_MIN_BYTES", "BuildEvent", "forward_to_export",
           "generate_c", "generated_units", "jacobian_like", "large_callees", "largest_function_bytes",
           "optimisation_flag"]

# -O2 with the host's vector instructions makes small functions faster than -O1; a large
# function costs gcc much longer at -O2 for little speed, so -O1 there
# (benchmarks/first_solve.py measures both).
O2_MAX_FUNCTION_BYTES = 150_000
#: Sources above this size are split into translation units compiled at once (:func:`generated_units`).
SPLIT_MIN_BYTES = 100_000
#: SX functions called with at least this many instructions are parts of their own in
#: :func:`generated_units` (smaller ones are copied into every unit that calls them).
SHARED_MIN_INSTRUCTIONS = 2000


@dataclass(frozen=True)
class BuildEvent:
    """What a compilation is doing, attached to its log records as ``record.pinmpc_build``
    (logger ``mpc.codegen.progress``): an application shows it as progress (the ``pinmpc``
    command does, on stderr), a library user sees the records' messages.

    Attributes:
        phase: 'start', 'done' or 'failed'.
        name: the library's name.
        functions: the CasADi functions it holds.
        source_bytes: size of its C source (all translation units).
        units: translation units, compiled at most :data:`toolkit.compiler.MAX_JOBS` at once.
        optimisation: gcc's -O flag of each unit.
        elapsed_s: seconds since the start (0 at the start).
        optimised: for a quick -O0 build of a very large source, the library that a
            background process builds at the usual levels for the next runs.
        background_pid: that process, at the end ('done').
    """

    phase: str
    name: str
    functions: tuple[str, ...]
    source_bytes: int
    units: int
    optimisation: tuple[str, ...]
    elapsed_s: float = 0.0
    optimised: str | None = None
    background_pid: int | None = None

    def describe(self) -> str:
        """One line: what is compiled, e.g. 'f, jac_f (0.3 MB of C, -O1, 2 units)'."""
        names = ", ".join(self.functions[:4]) + (f" and {len(self.functions) - 4} more"
                                                 if len(self.functions) > 4 else "")
        levels = "/".join(sorted(set(self.optimisation)))
        units = f", {self.units} units in parallel" if self.units > 1 else ""
        quick = "; optimised in the background for the next runs" if self.optimised else ""
        return f"{self.name}: {names} ({self.source_bytes / 1e6:.1f} MB of C, {levels}{units}{quick})"


def optimisation_flag(source: str) -> str:
    """gcc's -O level for one translation unit of generated C: -O2 while its largest
    function is at most :data:`O2_MAX_FUNCTION_BYTES` of C, else -O1. gcc's time grows
    faster than a function's size (register allocation over one straight-line body), so
    the size of the largest function, not of the unit, decides."""
    return "-O2" if largest_function_bytes(source) <= O2_MAX_FUNCTION_BYTES else "-O1"


def largest_function_bytes(source: str) -> int:
    """Size of the longest function body of a CasADi-generated C source (bytes)."""
    starts = [m.start() for m in _FUNCTION_START.finditer(source)] + [len(source)]
    return max((b - a for a, b in itertools.pairwise(starts)), default=len(source))


_FUNCTION_START = re.compile(r"^(?:static |CASADI_SYMBOL_EXPORT )?\w[\w *]* \**\w+\([^;{]*\) ?\{", re.MULTILINE)


def generated_units(name: str, functions: Sequence[ca.Function]) -> list[str]:
    """The C of ``functions`` as translation units of one library named ``name``: one unit
    up to :data:`SPLIT_MIN_BYTES`, else at most :data:`toolkit.compiler.MAX_JOBS` units of
    about equal size, which :func:`compile_shared_object` compiles at once.

    The parts are the functions and the large SX functions they call (at least
    :data:`SHARED_MIN_INSTRUCTIONS`, e.g. a robot's ABA derivatives inside the RTI's
    sensitivities), each placed, largest first, in the lighter unit: a called part that
    lives in another unit is exported there and called through its exported name, so its C
    is compiled once (:func:`forward_to_export`), not in every unit that calls it.
    """
    if len(functions) < 2 and not large_callees(functions):
        return [generate_c(name, functions)]
    parts = _parts(functions)
    sizes = {k: len(generate_c(f"{name}_probe", [f])) for k, f in parts.items()}
    if sum(sizes[_key(f)] for f in functions) <= SPLIT_MIN_BYTES or len(parts) < 2:
        return [generate_c(name, functions)]  # one unit: shared dependencies once
    # Own size: a part's C without the parts it calls (placed on their own); a part called
    # through another one is inside that one's size already.
    own = {}
    for k, f in parts.items():
        called = {_key(c): c for c in _callees(f) if _key(c) in parts}
        nested = {_key(d) for c in called.values() for d in _callees(c)}
        own[k] = max(1, sizes[k] - sum(sizes[c] for c in called if c not in nested))
    units: list[list[int]] = [[] for _ in range(MAX_JOBS)]
    load = [0] * MAX_JOBS
    for k in sorted(parts, key=lambda k: -own[k]):
        u = load.index(min(load))
        units[u].append(k)
        load[u] += own[k]
    home = {k: u for u, keys in enumerate(units) for k in keys}
    out = []
    for u, keys in enumerate(units):
        if not keys:
            continue
        source = generate_c(f"{name}_u{u}", [parts[k] for k in keys])
        for k, f in parts.items():
            if home[k] != u:
                source = forward_to_export(source, f.name())
        out.append(source)
    return out


def _key(f: ca.Function) -> int:
    return hash(f)  # the same CasADi function, whatever Python wrapper holds it


def _callees(f: ca.Function) -> list[ca.Function]:
    return list(f.find_functions(-1))


def large_callees(functions: Sequence[ca.Function]) -> list[ca.Function]:
    """The SX functions called (at any depth) with :data:`SHARED_MIN_INSTRUCTIONS` or more,
    whose names are unique among everything called (they become exported names)."""
    found: dict[int, ca.Function] = {}
    names: dict[str, set[int]] = {}
    for f in functions:
        names.setdefault(f.name(), set()).add(_key(f))
        for c in _callees(f):
            names.setdefault(c.name(), set()).add(_key(c))
            if c.is_a("SXFunction") and c.n_instructions() >= SHARED_MIN_INSTRUCTIONS:
                found[_key(c)] = c
    return [c for c in found.values() if len(names[c.name()]) == 1]


def _parts(functions: Sequence[ca.Function]) -> dict[int, ca.Function]:
    parts = {_key(f): f for f in functions}
    for c in large_callees(functions):
        parts.setdefault(_key(c), c)
    return parts


_STATIC_SIGNATURE = "(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem)"


def forward_to_export(source: str, function: str) -> str:
    """``source`` with the static copy of ``function`` (a dependency CasADi wrote into it)
    replaced by a call to its exported name, defined in another unit of the same library:
    same arguments and work vectors, so the callers are unchanged. A source without such a
    copy (or in a layout this does not recognise) is returned as it is: then the copy is
    compiled here too, which costs time, never correctness."""
    header = re.compile(rf"/\* {re.escape(function)}:\([^\n]*\*/\nstatic int (casadi_f\d+)"
                        rf"{re.escape(_STATIC_SIGNATURE)} {{\n")
    m = header.search(source)
    if m is None:
        return source
    end = source.find("\n}\n", m.end())
    if end < 0:
        return source
    stub = (f"int {function}{_STATIC_SIGNATURE};\n/* {function}: compiled in another unit */\n"
            f"static int {m.group(1)}{_STATIC_SIGNATURE} {{\n  return {function}(arg, res, iw, w, mem);\n}}\n")
    return source[:m.start()] + stub + source[end + 3:]


def generate_c(name: str, functions: Sequence[ca.Function]) -> str:
    """One CasADi code generator named ``name`` holding ``functions``: its C."""
    gen = ca.CodeGenerator(name, {"with_header": False})
    for f in functions:
        gen.add(f)
    return gen.dump()


def jacobian_like(f: ca.Function, jacobian: ca.Function) -> ca.Function:
    """``jacobian`` renamed and checked as ``f``'s ``jac_<name>`` (inputs: f's inputs and
    its nominal outputs; outputs: ∂out_i/∂in_j for every pair), the Function ``casadi.external``
    calls for f's first derivatives. Raises :class:`SolverError` on another signature."""
    ref = f.jacobian()
    if (jacobian.n_in(), jacobian.n_out()) != (ref.n_in(), ref.n_out()) or any(
            jacobian.size_in(i) != ref.size_in(i) for i in range(ref.n_in())) or any(
            jacobian.size_out(i) != ref.size_out(i) for i in range(ref.n_out())):
        raise SolverError(f"the Jacobian given for {f.name()} is {jacobian}, expected the signature of {ref}")
    sym = ca.SX if jacobian.is_a("SXFunction") else ca.MX
    ins = [sym.sym(ref.name_in(i), ref.sparsity_in(i)) for i in range(ref.n_in())]
    return ca.Function(ref.name(), ins, jacobian.call(ins), ref.name_in(), ref.name_out())

"""A CasADi SX Function as plain data, rebuilt op by op by another CasADi version.

pinmpc's dynamics are SX Functions built with casadi 3.8 (Pinocchio's ABA through the
bridge); the acados venv has casadi 3.6.7, which refuses 3.8's serialisation
(``Function.deserialize`` and ``Function.load``: "Object written in version 9 but can only
read version 1...6"). The SX algorithm itself is version independent: a list of
instructions (``Function.instruction_id``, ``instruction_input``, ``instruction_output``,
``instruction_constant``) on a work vector. :func:`export_function` writes it as JSON-able
data with the operations by *name* (``OP_ADD``, ``OP_SIN``, ...: their numbers may differ
between versions); :func:`rebuild_function` replays it with ``SX.unary`` / ``SX.binary``
of the same operations in whatever casadi imports it, which gives the same expression
graph, operation for operation, hence the same floating-point results.

This module imports only casadi and the standard library: it runs in pinmpc's venv
(export, and the round-trip test) and in the acados venv (rebuild).
"""

from __future__ import annotations

from typing import Any

import casadi as ca

FORMAT = "casadi-sx-instructions-1"


def _op_names() -> dict[int, str]:
    """This casadi's operation numbers -> names (``OP_...``)."""
    return {int(getattr(ca, n)): n for n in dir(ca) if n.startswith("OP_") and isinstance(getattr(ca, n), int)}


def _sparsity(sp: ca.Sparsity) -> list[Any]:
    return [sp.size1(), sp.size2(), [int(i) for i in sp.colind()], [int(i) for i in sp.row()]]


def export_function(f: ca.Function) -> dict[str, Any]:
    """The SX Function ``f`` as data: its inputs' and outputs' names and sparsities, the
    work vector's size and the instructions ``[op name, outputs, inputs]`` (+ the value
    for ``OP_CONST``). Refuses anything but an SX Function without free variables whose
    instructions are elementary operations (no calls of other functions)."""
    if not f.is_a("SXFunction"):
        raise ValueError(f"{f.name()}: only an SX Function can be exported as instructions, got {f.class_name()}")
    if f.has_free():
        raise ValueError(f"{f.name()}: has free variables {f.free_sx()}")
    names = _op_names()
    instructions: list[list[Any]] = []
    for k in range(f.n_instructions()):
        op = names.get(int(f.instruction_id(k)))
        if op is None or op in ("OP_CALL", "OP_PARAMETER"):
            raise ValueError(f"{f.name()}: instruction {k} ({op or f.instruction_id(k)}) cannot be exported")
        row = [op, [int(i) for i in f.instruction_output(k)], [int(i) for i in f.instruction_input(k)]]
        if op == "OP_CONST":
            row.append(float(f.instruction_constant(k)))
        instructions.append(row)
    return {"format": FORMAT, "casadi": ca.__version__, "name": f.name(), "work_size": int(f.sz_w()),
            "inputs": [{"name": f.name_in(i), "sparsity": _sparsity(f.sparsity_in(i))} for i in range(f.n_in())],
            "outputs": [{"name": f.name_out(i), "sparsity": _sparsity(f.sparsity_out(i))} for i in range(f.n_out())],
            "instructions": instructions}


def rebuild_function(graph: dict[str, Any], name: str | None = None) -> ca.Function:
    """The SX Function of :func:`export_function`'s data, rebuilt in this casadi with the
    same operations in the same order."""
    if graph.get("format") != FORMAT:
        raise ValueError(f"not an exported SX graph (format {graph.get('format')!r}, expected {FORMAT!r})")
    ops = {n: i for i, n in _op_names().items()}
    inputs = [ca.SX.sym(s["name"], ca.Sparsity(*s["sparsity"])) for s in graph["inputs"]]
    outputs: list[list[Any]] = [[ca.SX(0)] * len(s["sparsity"][3]) for s in graph["outputs"]]
    work: list[Any] = [None] * int(graph["work_size"])
    for k, (op, out, arg, *value) in enumerate(graph["instructions"]):
        if op == "OP_INPUT":
            work[out[0]] = inputs[arg[0]].nz[arg[1]]
        elif op == "OP_OUTPUT":
            outputs[out[0]][out[1]] = work[arg[0]]
        elif op == "OP_CONST":
            work[out[0]] = ca.SX(value[0])
        elif op not in ops:
            raise ValueError(f"instruction {k}: casadi {ca.__version__} has no operation {op}")
        elif len(arg) == 1:
            work[out[0]] = ca.SX.unary(ops[op], work[arg[0]])
        elif len(arg) == 2:
            work[out[0]] = ca.SX.binary(ops[op], work[arg[0]], work[arg[1]])
        else:
            raise ValueError(f"instruction {k}: {op} with {len(arg)} arguments is not an SX operation")
    result = [ca.SX(ca.Sparsity(*s["sparsity"]), ca.vertcat(*nz) if nz else ca.SX(0, 1))
              for s, nz in zip(graph["outputs"], outputs)]
    return ca.Function(name or graph["name"], inputs, result, [s["name"] for s in graph["inputs"]],
                       [s["name"] for s in graph["outputs"]])

"""The first solve on a new robot: wall time of the whole command with an empty cache, and
the steady state once the cache is warm.

Per robot (``--robots``: planar_2dof, ur5, panda, kinova and the 6-PGK's own problem) and
per source tree (``--tree NAME=PATH``, default the installed package; e.g. ``--tree
before=/tmp/before`` for a copy of an older checkout with the same compiled extensions
copied into it), the
trees interleaved and each command run ``--repeats`` times (medians):

``cold solve``  ``pinmpc solve PROBLEM --robot R --json`` in a fresh ``PINMPC_CACHE_DIR``:
                wall time of the whole command (import, bridge, C generation, gcc, solve,
                checks), and the plan's own solve time.
``warm solve``  the same command again on that cache (once a background build, if any, is
                done), ``--warm-runs`` times: medians of wall and the plan's solve time (the
                steady state).
``cold rti``    ``pinmpc mpc rest-to-rest --robot R --solver rti --duration 2`` in a fresh
                cache (joint-space robots): wall.
``warm rti``    again on that cache (``--warm-runs`` times): wall and the median RTI step
                (preparation + feedback).

Then, in this process (this tree only), per robot: the C of f + its Jacobian, CasADi's AD
against Pinocchio's analytic derivatives (``mpc.transcription.hessian.state_jacobian``): instructions,
MB of C, generation time, gcc time at the -O level the cache would use. The machine is
shared: compare only figures of one run. No speed is asserted anywhere.

Run::

    .venv/bin/python benchmarks/first_solve.py [--repeats 1] [--warm-runs 3]
        [--robots panda pgk6] [--kinds solve rti] [--tree before=/tmp/before] [--no-commands | --no-sources]

Writes ``out/bench/first_solve.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parent.parent

DEFAULT_JSON = ROOT / "out" / "bench" / "first_solve.json"
ROBOTS = ("planar_2dof", "ur5", "panda", "kinova", "pgk6")


def _command(robot: str, rti: bool, out: Path) -> list[str]:
    if robot == "pgk6":
        return ["solve", "pgk6-rest-to-rest", "--json", str(out)]
    if rti:
        return ["mpc", "rest-to-rest", "--robot", robot, "--solver", "rti", "--duration", "2", "--no-progress",
                "--json", str(out)]
    return ["solve", "rest-to-rest", "--robot", robot, "--json", str(out)]


def _wait_for_background(cache: Path, timeout_s: float = 900.0) -> float:
    """Seconds waited for the cache's background builds (``*.building`` locks) to end."""
    start = time.perf_counter()
    while list(cache.glob("*.building")) and time.perf_counter() - start < timeout_s:
        time.sleep(0.5)
    return time.perf_counter() - start


def _run(tree: Path | None, args: list[str], cache: Path) -> dict[str, Any]:
    """One command in ``tree`` (None: the installed package) with ``cache``: wall time, exit
    code, its JSON's figures."""
    out = Path(args[-1])
    out.unlink(missing_ok=True)
    env = dict(os.environ, PINMPC_CACHE_DIR=str(cache), OPENBLAS_NUM_THREADS="1")
    cwd = cache.parent  # outside the repository: ``-m`` puts the working directory on sys.path
    if tree is not None:
        env["PYTHONPATH"] = str(tree)
        cwd = tree
    start = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "pinmpc", *args], capture_output=True, text=True, env=env, cwd=cwd,
                          check=False)
    row: dict[str, Any] = {"wall_s": time.perf_counter() - start, "code": proc.returncode}
    if proc.returncode != 0 or not out.exists():
        row["error"] = proc.stderr.strip().splitlines()[-1:] if proc.stderr.strip() else "no output"
        return row
    data = json.loads(out.read_text())
    if "solve_time_s" in data:
        refined = data.get("extra", {}).get("refined_from", [])
        row["solve_s"] = data["solve_time_s"] + sum(r.get("solve_time_s", 0.0) for r in refined)
        row["success"] = data.get("success")
    if "median_step_time_s" in data:
        row["step_ms"] = 1e3 * data["median_step_time_s"]
    row["stderr"] = [ln for ln in proc.stderr.splitlines() if "compil" in ln][:4]
    return row


def _warm(tree: Path | None, args: list[str], cache: Path, runs: int) -> dict[str, Any]:
    """The command ``runs`` times on the warm cache: the medians, and every run."""
    all_runs = [_run(tree, args, cache) for _ in range(runs)]
    out: dict[str, Any] = {"runs": all_runs}
    for field in ("wall_s", "solve_s", "step_ms"):
        values = [r[field] for r in all_runs if field in r]
        if values:
            out[field] = float(np.median(values))
    errors = [r["error"] for r in all_runs if "error" in r]
    if errors:
        out["error"] = errors[0]
    return out


def bench_commands(trees: dict[str, Path | None], robots: list[str], repeats: int, warm_runs: int = 1,
                   kinds: tuple[str, ...] = ("solve", "rti")) -> dict[str, Any]:
    rows: dict[str, dict[str, list[dict[str, Any]]]] = {}
    with tempfile.TemporaryDirectory(prefix="first_solve_") as tmp:
        for rep in range(repeats):
            for robot in robots:
                for name, tree in trees.items():  # interleaved: the same load for both
                    for kind in (kinds if robot != "pgk6" else ("solve",)):
                        cache = Path(tmp) / f"{name}_{robot}_{kind}_{rep}"
                        out = Path(tmp) / f"{name}_{robot}_{kind}.json"
                        args = _command(robot, kind == "rti", out)
                        cold = _run(tree, args, cache)
                        cold["background_wait_s"] = _wait_for_background(cache)
                        warm = _warm(tree, args, cache, warm_runs)
                        key = f"{robot} {kind}"
                        rows.setdefault(key, {}).setdefault(name, []).append({"cold": cold, "warm": warm})
                        print(f"  {key:18s} {name:8s} cold {cold['wall_s']:6.1f} s, warm {warm['wall_s']:6.1f} s"
                              + (f", solve {warm['solve_s']:.3f} s" if "solve_s" in warm else "")
                              + (f", step {warm['step_ms']:.2f} ms" if "step_ms" in warm else "")
                              + (f"  ERROR {cold.get('error') or warm.get('error')}"
                                 if "error" in cold or "error" in warm else ""), flush=True)
    return rows


def _median(runs: list[dict[str, Any]], phase: str, field: str) -> float | None:
    values = [r[phase][field] for r in runs if field in r[phase]]
    return float(np.median(values)) if values else None


def bench_sources(robots: list[str]) -> dict[str, Any]:
    """f + Jacobian per robot: CasADi's AD against the analytic derivatives."""
    from mpc import codegen
    from mpc.formulation.model import robot_model
    from mpc.transcription.hessian import state_jacobian
    from toolkit.robot import load_robot

    out: dict[str, Any] = {}
    for robot in robots:
        if robot == "pgk6":
            from mpc.presets.pgk6 import platform_model
            from toolkit.pgk6 import load_pgk6

            model = platform_model(load_pgk6())
        else:
            model = robot_model(load_robot(robot))
        f = model.f
        variants = {"ad": f.jacobian()}
        analytic = state_jacobian(model)
        if analytic is not None:
            variants["analytic"] = codegen.jacobian_like(f, analytic)
        row: dict[str, Any] = {"f_instructions": f.n_instructions()}
        for label, jac in variants.items():
            start = time.perf_counter()
            units = codegen.generated_units(f"{f.name()}_bench", [f, jac])
            generate_s = time.perf_counter() - start
            size = sum(len(u) for u in units)
            entry = {"jacobian_instructions": jac.n_instructions(), "source_MB": size / 1e6, "units": len(units),
                     "generate_s": generate_s, "optimisation": [codegen.optimisation_flag(u) for u in units]}
            if size <= codegen.BACKGROUND_MIN_BYTES or "--gcc-all" in sys.argv:
                with tempfile.TemporaryDirectory() as cache:
                    os.environ["PINMPC_CACHE_DIR"] = cache
                    start = time.perf_counter()
                    codegen.compile_shared_object(units, f"{f.name()}_bench")
                    entry["gcc_s"] = time.perf_counter() - start
            row[label] = entry
        out[robot] = row
        print(f"  {robot:12s} " + ", ".join(
            f"{k}: {v['jacobian_instructions']} instr, {v['source_MB']:.2f} MB, {v['units']} unit(s), "
            f"gcc {v.get('gcc_s', float('nan')):.1f} s" for k, v in row.items() if isinstance(v, dict)), flush=True)
    return out


def print_table(rows: dict[str, Any], trees: list[str]) -> None:
    print("\n| command | tree | cold wall (s) | warm wall (s) | warm solve (s) | warm RTI step (ms) |")
    print("|---|---|---|---|---|---|")
    for key, per_tree in rows.items():
        for name in trees:
            runs = per_tree.get(name, [])
            cells = [_median(runs, "cold", "wall_s"), _median(runs, "warm", "wall_s"), _median(runs, "warm", "solve_s"),
                     _median(runs, "warm", "step_ms")]
            print(f"| {key} | {name} | " + " | ".join("-" if c is None else f"{c:.3g}" for c in cells) + " |")


def main(argv: list[str] | None = None) -> int:
    from toolkit.results import write_json

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robots", nargs="+", default=list(ROBOTS), choices=ROBOTS)
    ap.add_argument("--tree", action="append", default=[], metavar="NAME=PATH",
                    help="a source tree to run the commands from, with its compiled extensions copied in "
                         "(repeatable; default: the installed package)")
    ap.add_argument("--repeats", type=int, default=1, help="cold runs (a new cache each)")
    ap.add_argument("--warm-runs", type=int, default=3, help="warm runs after each cold one (medians)")
    ap.add_argument("--kinds", nargs="+", default=["solve", "rti"], choices=["solve", "rti"])
    ap.add_argument("--no-commands", action="store_true", help="only the in-process source measurements")
    ap.add_argument("--no-sources", action="store_true", help="only the commands")
    ap.add_argument("--gcc-all", action="store_true", help="also time gcc on sources that would build in the background")
    ap.add_argument("--json", type=Path, default=DEFAULT_JSON)
    args = ap.parse_args(argv)
    trees: dict[str, Path | None] = ({k: Path(v).resolve() for k, v in (t.split("=", 1) for t in args.tree)}
                                     or {"installed": None})
    for name, tree in trees.items():
        if tree is not None and not list((tree / "toolkit").glob("_bridge*.so")):
            ap.error(f"--tree {name}={tree}: no compiled bridge in its toolkit/ (copy the built "
                     "toolkit/_bridge*.so, mpc/rti/_hpipm*.so and pinmpc/_sigint*.so there, or leave --tree out "
                     "to run the installed package)")
    report: dict[str, Any] = {"trees": {k: str(v or "installed package") for k, v in trees.items()},
                              "repeats": args.repeats}
    if not args.no_commands:
        print("commands (empty cache, then warm):")
        report["commands"] = bench_commands(trees, args.robots, args.repeats, args.warm_runs, tuple(args.kinds))
        print_table(report["commands"], list(trees))
    if not args.no_sources:
        print("\nf + Jacobian, this tree:")
        report["sources"] = bench_sources(args.robots)
    write_json(args.json, report)
    print(f"\nJSON written to {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

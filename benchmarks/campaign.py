"""Campaign throughput: scenarios per second on 1 and 2 Dask workers against a plain loop.

The same scenarios (seed 001's arm, NMPC by default, controller model exact and the seed's
mismatch b1 = 180, b2 = 45, measurement noise sigma = sqrt(pi/25) rad, ``--scenarios``
noise draws in all, ``--duration`` s each) run

``sequential``  one after another in this process with one reused controller per
                (controller, mismatch) (``mpc.campaign.worker.run_scenario``, the honest
                baseline: no Dask, no files, controller builds included, imports not);
``2 processes`` the machine's ceiling for two workers: the sequential loop's scenarios
                split in two halves, each run by the same loop in its own process
                (``multiprocessing``, no Dask, no files), the wall time from the start of
                both loops (imports and pool start excluded) to the end of the slower
                one. Whatever separates this row from the sequential one's 2x is the
                machine's (two loops sharing its two cores), not the campaign runner's.
``N workers``   ``mpc.campaign.run_campaign`` on a LocalCluster of N processes, the wall
                time from the call to the compacted table: cluster start, worker imports,
                one controller build per worker and key, part files and the compaction all
                included.

With ``--repeats R`` the rows alternate over R rounds; each row reports its median, and its
speed-up per round against the same round's sequential loop (machine load comes in spells).

Per row: wall time, scenarios/s, speed-up over the sequential loop, time to the first
result (start-up), and the overhead per scenario, (wall x workers - sum of the
scenarios' own wall times) / scenarios: what a scenario costs beyond its closed loop
(dispatch, idle workers at start and end, start-up spread over the campaign). No speed
is asserted anywhere; on a shared machine compare the rows of one run.

Run::

    .venv/bin/python benchmarks/campaign.py [--scenarios 200] [--duration 10] [--quick]

Writes ``out/bench/campaign.json``.

A multi-machine cluster: start ``dask scheduler`` on one host and ``dask worker
tcp://HOST:8786 --nworkers K --nthreads 1`` on each machine, then
``pinmpc campaign run SPEC.toml --out DIR --scheduler tcp://HOST:8786``. Every worker needs
the same pinmpc installed (``pip install .`` with the compiled bridge, the same pinned
pin/casadi and ``dask[distributed]``), ``OPENBLAS_NUM_THREADS=1`` in its environment, and
its own compile cache (``PINMPC_CACHE_DIR``; the first scenario on each machine compiles or
loads the controllers). Only the driver writes DIR: the workers need no shared file system.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

DEFAULT_JSON = Path(__file__).resolve().parent.parent / "out" / "bench" / "campaign.json"
NOISE_STD = 0.3545  # sqrt(pi / 25) rad: seed 001's noise experiment


def _spec(scenarios: int, duration: float, controller: str) -> Any:
    from mpc.campaign import parse_spec

    return parse_spec({
        "name": "bench-campaign", "problem": "rest-to-rest", "duration": duration,
        "controllers": [{"name": controller, "kind": controller}],
        "grid": {"mismatch": [0, "seed"], "noise_std": [NOISE_STD]},
        "draws": {"count": max(1, scenarios // 2), "seed": 0},
    }, "benchmark")


def _loop(spec: Any, part: int = 0, parts: int = 1, t_start: float = 0.0) -> tuple[float, list[dict[str, Any]]]:
    """The plain loop over the spec's scenarios ``[part::parts]`` in this process, one reused
    controller per key, started at ``t_start`` (time.time; 0: now): (its wall s, its rows)."""
    from mpc.campaign import expand
    from mpc.campaign.worker import clear_cache, run_scenario

    scenarios = expand(spec)[part::parts]
    clear_cache()
    time.sleep(max(0.0, t_start - time.time()))
    start = time.perf_counter()
    rows = [run_scenario(sc)[0] for sc in scenarios]
    return time.perf_counter() - start, rows


def _busy_errors(rows: list[dict[str, Any]]) -> tuple[float, int]:
    """The scenarios' summed wall time (s) and the count of failed ones."""
    return sum(r["wall_time_s"] for r in rows), sum(r["status"] != "ok" for r in rows)


def bench_sequential(spec: Any) -> dict[str, Any]:
    wall, rows = _loop(spec)
    busy, errors = _busy_errors(rows)
    return {"label": "sequential", "workers": 1, "scenarios": len(rows), "wall_s": wall,
            "scenarios_per_s": len(rows) / wall, "first_result_s": rows[0]["wall_time_s"],
            "overhead_per_scenario_s": (wall - busy) / len(rows), "errors": errors, "busy_s": busy}


def _run_half(args: tuple[Any, int, int, float]) -> tuple[float, float, int]:
    """One process's share of :func:`bench_processes`: (its loop's wall s, its scenarios'
    summed wall s, errors); both halves start at the same ``t_start``."""
    wall, rows = _loop(*args)
    return (wall, *_busy_errors(rows))


def bench_processes(spec: Any, processes: int = 2) -> dict[str, Any]:
    """The sequential loop split over ``processes`` plain processes (no Dask): the ceiling
    of any runner on this machine."""
    import multiprocessing as mp

    from mpc.campaign import expand

    n = len(expand(spec))
    with mp.get_context("spawn").Pool(processes) as pool:
        pool.map(abs, range(processes))  # the processes are up before the clock starts
        # Both loops start 3 s from now: the pool's imports are done by then.
        t_start = time.time() + 3.0
        out = pool.map(_run_half, [(spec, i, processes, t_start) for i in range(processes)])
    wall = max(o[0] for o in out)
    busy = sum(o[1] for o in out)
    return {"label": f"{processes} processes", "workers": processes, "scenarios": n, "wall_s": wall,
            "scenarios_per_s": n / wall, "first_result_s": None,
            "overhead_per_scenario_s": (wall * processes - busy) / n, "errors": sum(o[2] for o in out),
            "busy_s": busy}


def bench_campaign(spec: Any, workers: int, batch_size: int | None = None) -> dict[str, Any]:
    from mpc.campaign import ResultStore, run_campaign

    cpu = time.process_time()
    with tempfile.TemporaryDirectory() as tmp:
        summary = run_campaign(spec, Path(tmp) / "out", workers=workers, batch_size=batch_size)
        cpu = time.process_time() - cpu
        rows = ResultStore(Path(tmp) / "out").read().to_pylist()
    busy = sum(r["wall_time_s"] for r in rows)
    label = f"{workers} worker{'s' if workers > 1 else ''}" + (f" b{batch_size}" if batch_size else "")
    return {"label": label, "workers": workers, "batch_size": batch_size, "scenarios": len(rows),
            "wall_s": summary.wall_time_s, "scenarios_per_s": len(rows) / summary.wall_time_s,
            "first_result_s": summary.first_result_s,
            "overhead_per_scenario_s": (summary.wall_time_s * workers - busy) / len(rows),
            "errors": sum(r["status"] != "ok" for r in rows), "busy_s": busy, "driver_cpu_s": cpu}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenarios", type=int, default=200, help="scenarios (noise draws x 2 models), default 200")
    p.add_argument("--duration", type=float, default=10.0, help="closed-loop time per scenario (s), default 10")
    p.add_argument("--controller", choices=["nmpc", "rti", "ctc"], default="nmpc", help="default nmpc")
    p.add_argument("--workers", default="1,2", help="worker counts to measure, comma-separated (default 1,2)")
    p.add_argument("--batch-sizes", default="",
                   help="scenarios per Dask task to compare, comma-separated (default: the runner's choice)")
    p.add_argument("--no-processes", action="store_true", help="leave out the 2-process ceiling row")
    p.add_argument("--repeats", type=int, default=1, help="rounds of all rows, alternating (default 1); medians")
    p.add_argument("--quick", action="store_true", help="40 scenarios of 3 s")
    p.add_argument("--json", type=Path, default=DEFAULT_JSON, help=f"output (default {DEFAULT_JSON})")
    args = p.parse_args(argv)
    if args.quick:
        args.scenarios, args.duration = 40, 3.0
    import logging

    logging.getLogger("distributed").setLevel(logging.ERROR)
    spec = _spec(args.scenarios, args.duration, args.controller)
    print(f"{args.scenarios} scenarios of {args.duration:g} s ({args.controller} on the arm, mismatch 0 / seed, "
          f"noise {NOISE_STD} rad); {os.cpu_count()} cores", flush=True)
    sizes = [int(x) for x in args.batch_sizes.split(",") if x.strip()] or [None]
    counts = [int(x) for x in args.workers.split(",")]
    rounds: list[list[dict[str, Any]]] = []
    for r in range(args.repeats):  # the rows alternate, so that a noisy spell hits them all alike
        runs = [lambda: bench_sequential(spec)]
        if not args.no_processes:
            runs.append(lambda: bench_processes(spec, 2))
        runs += [lambda w=w, s=s: bench_campaign(spec, w, s) for w in counts for s in sizes]
        rounds.append([])
        for run in runs:
            rounds[-1].append(run())
            print(f"  round {r + 1}/{args.repeats} {rounds[-1][-1]['label']}: {rounds[-1][-1]['wall_s']:.1f} s",
                  flush=True)
    rows = []
    for i, first in enumerate(rounds[0]):
        runs_i = [rnd[i] for rnd in rounds]
        row = dict(first)
        for key in ("wall_s", "busy_s", "overhead_per_scenario_s"):
            row[key] = statistics.median(x[key] for x in runs_i)
        if first["first_result_s"] is not None:
            row["first_result_s"] = statistics.median(x["first_result_s"] for x in runs_i)
        row["scenarios_per_s"] = row["scenarios"] / row["wall_s"]
        row["errors"] = max(x["errors"] for x in runs_i)
        row["wall_s_runs"] = [x["wall_s"] for x in runs_i]
        # Paired with the sequential loop of the same round (the same spell of machine load).
        row["speedup_runs"] = [rnd[0]["wall_s"] / rnd[i]["wall_s"] for rnd in rounds]
        rows.append(row)
    base = rows[0]["wall_s"]
    print(f"\n{'run':<15}{'wall s':>9}{'scen/s':>9}{'speed-up':>10}{'per round':>20}{'first s':>9}"
          f"{'overhead ms/scen':>18}{'errors':>8}")
    for r in rows:
        r["speedup_vs_sequential"] = base / r["wall_s"]
        per_round = " ".join(f"{x:.2f}" for x in r["speedup_runs"])
        first = "-" if r["first_result_s"] is None else format(r["first_result_s"], ".2f")
        print(f"{r['label']:<15}{r['wall_s']:>9.1f}{r['scenarios_per_s']:>9.2f}{r['speedup_vs_sequential']:>9.2f}x"
              f"{per_round:>20}{first:>9}{1e3 * r['overhead_per_scenario_s']:>18.1f}{r['errors']:>8d}")
    payload = {"repeats": args.repeats, "scenarios": args.scenarios, "duration_s": args.duration,
               "controller": args.controller, "cores": os.cpu_count(), "rows": rows}
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(payload, indent=1) + "\n")
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

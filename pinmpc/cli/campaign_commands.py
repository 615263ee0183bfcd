"""``pinmpc campaign run SPEC.toml --out DIR`` and ``pinmpc campaign report DIR``: robustness
studies as distributions of closed loops, on Dask distributed (:mod:`mpc.campaign`)."""

from __future__ import annotations

import argparse
import logging

from .common import EXIT_OK, Parser, add_command, check_output_dir, positive_int, wrote

__all__ = ["cmd_report", "cmd_run", "register"]


def cmd_run(args: argparse.Namespace) -> int:
    from mpc.campaign import load_spec, run_campaign

    spec = load_spec(args.spec)  # refused (exit 2, field named) before any worker starts
    check_output_dir(f"--out {args.out}", args.out)
    if not getattr(args, "verbose", False):  # Dask's scheduler logs every worker's start and stop
        import distributed  # noqa: F401  (its import sets its loggers' levels: override them after)

        for name in ["distributed", *(n for n in logging.root.manager.loggerDict if n.startswith("distributed."))]:
            logging.getLogger(name).setLevel(logging.ERROR)
    where = f"scheduler {args.scheduler}" if args.scheduler else f"{args.workers} local workers"
    print(f"campaign '{spec.name}' -> {args.out} on {where}")
    summary = run_campaign(spec, args.out, workers=args.workers, scheduler=args.scheduler, limit=args.limit,
                           batch_size=args.batch_size, retry_failed=args.retry_failed,
                           progress=not args.no_progress)
    left = summary.total - summary.skipped - summary.recorded
    print(f"{summary.total} scenarios: {summary.skipped} already done, {summary.recorded} run now "
          f"({summary.failed} failed with an error), {left} left; {summary.wall_time_s:.1f} s"
          + (f" on {summary.workers} workers" if summary.workers else ""))
    wrote(summary.out / "results.parquet")
    return EXIT_OK


def cmd_report(args: argparse.Namespace) -> int:
    import json

    from mpc.campaign import write_report

    check_output_dir(f"--out {args.out}" if args.out else f"{args.dir} (the report's folder: --out)",
                     args.dir if args.out is None else args.out)
    paths = write_report(args.dir, args.out)
    summary = json.loads(paths["summary"].read_text())
    print(f"campaign '{summary['campaign']}': {summary['scenarios']} scenarios, {summary['errors']} errors, "
          f"success rate {summary['success_rate']:.1%}")
    for point in summary["grid_points"]:
        fe = point["final_error"]["median"]
        print(f"  {point['robot']:<12} {point['controller']:<14} mismatch {point['mismatch']:<6} "
              f"noise {point['noise_std']:<7g} n = {point['scenarios']:<5} success {point['success_rate']:>6.1%}  "
              f"median final error {fe:.3g}")
    for path in paths.values():
        wrote(path)
    return EXIT_OK


def register(sub: argparse._SubParsersAction) -> None:
    p = add_command(sub, "campaign", help="robustness campaigns: many closed loops on Dask, as a table")
    csub = p.add_subparsers(dest="campaign_command", required=True, parser_class=Parser)
    r = add_command(csub, "run", help="run every scenario of a campaign file not yet in DIR")
    r.add_argument("spec", metavar="SPEC.toml", help="the campaign description (TOML)")
    r.add_argument("--out", required=True, metavar="DIR",
                   help="results directory; an existing one is resumed (finished scenarios are not rerun)")
    where = r.add_mutually_exclusive_group()
    where.add_argument("--workers", type=positive_int, default=2, help="local worker processes (default 2)")
    where.add_argument("--scheduler", metavar="ADDRESS",
                       help="a running Dask scheduler, e.g. tcp://host:8786 (its workers need pinmpc installed)")
    r.add_argument("--limit", type=positive_int, default=None, help="run at most N of the missing scenarios")
    r.add_argument("--batch-size", type=positive_int, default=None,
                   help="scenarios per Dask task (default: about 8 tasks per worker, at most 16 each)")
    r.add_argument("--retry-failed", action="store_true",
                   help="run again the scenarios recorded with an error (default: a recorded scenario is done)")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    r.set_defaults(func=cmd_run)
    rep = add_command(csub, "report", help="plots (PNG) and a JSON summary of a campaign's table")
    rep.add_argument("dir", metavar="DIR", help="the campaign's results directory")
    rep.add_argument("--out", metavar="DIR", default=None, help="where to write the report (default: DIR)")
    rep.set_defaults(func=cmd_report)

"""A campaign's directory: its results table (Parquet), trajectories and description.

Layout of DIR::

    campaign.json              the spec the last run used (for the report)
    results.parquet            the compacted table, one row per finished scenario
    parts/part-*.parquet       rows written as batches finish, not yet compacted
    trajectories/<id>.npz      t, x, u of a scenario (with output.trajectories)

Every file is written to a temporary name and renamed, so that a killed run leaves only
whole files; a part is the unit of progress. Readers take results.parquet plus every
part and keep the first row of each ``scenario_id``, so a crash between a compaction's
rename and the removal of its parts loses nothing and duplicates nothing.

A file damaged all the same (a full disk, a copy cut short: Parquet cannot read it) is set
aside as ``<name>.damaged`` beside it, with a warning naming it: its scenarios count as not
run, so the next ``run`` runs them again and a report leaves them out. A table of another
schema (another version's columns) is refused with the columns named, not set aside.
"""

from __future__ import annotations

import json
import logging
import os
import time
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from mpc.campaign.spec import CampaignError

logger = logging.getLogger(__name__)

__all__ = ["SCHEMA", "ResultStore"]

_STR, _F64, _I64, _BOOL = pa.string(), pa.float64(), pa.int64(), pa.bool_()
#: The table's columns (units: s, rad or m, N m or N, as the problem's).
SCHEMA = pa.schema([
    ("scenario_id", _STR), ("campaign", _STR), ("problem", _STR), ("robot", _STR), ("controller", _STR),
    ("kind", _STR), ("mismatch", _STR), ("noise_std", _F64), ("draw", _I64), ("seed", _I64), ("x0_std", _F64),
    ("duration", _F64), ("status", _STR), ("error", _STR), ("success", _BOOL), ("final_error", _F64),
    ("rms_error", _F64), ("max_torque", _F64), ("constraint_violation", _F64), ("step_time_median_s", _F64),
    ("step_time_p99_s", _F64), ("steps", _I64), ("failed_steps", _I64), ("cost", _F64), ("x0_perturbation", _F64),
    ("build_time_s", _F64), ("controller_cached", _BOOL), ("wall_time_s", _F64), ("worker", _STR),
    ("finished_at", _F64),
])


def _replace_atomic(target: Path, write: Any) -> Path:
    tmp = target.with_name(f".{target.name}.{os.getpid()}.tmp")
    write(tmp)
    os.replace(tmp, target)
    return target


class ResultStore:
    """The results directory of one campaign (see the module docstring)."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        if self.root.exists() and not self.root.is_dir():
            raise CampaignError(f"--out {self.root}: exists and is not a directory")
        self.parts = self.root / "parts"
        self.table_path = self.root / "results.parquet"
        self.trajectories = self.root / "trajectories"
        self._count = 0

    def create(self) -> None:
        self.parts.mkdir(parents=True, exist_ok=True)

    def write_spec(self, spec: dict[str, Any]) -> None:
        self.create()
        _replace_atomic(self.root / "campaign.json",
                        lambda tmp: tmp.write_text(json.dumps(spec, indent=1, sort_keys=True)))

    def read_spec(self) -> dict[str, Any] | None:
        """The spec of the last run (None: none, or a damaged file, which is set aside)."""
        path = self.root / "campaign.json"
        if not path.is_file():
            return None
        try:
            spec = json.loads(path.read_text())
        except (ValueError, UnicodeDecodeError) as exc:  # JSONDecodeError is a ValueError
            self._set_aside(path, f"not JSON: {exc}", "the campaign's settings are written again by the next run")
            return None
        return spec if isinstance(spec, dict) else None

    def _set_aside(self, path: Path, why: str, consequence: str) -> Path:
        """Rename a damaged ``path`` to ``<name>.damaged`` (``.damaged.1``... if taken) and say so."""
        target = path.with_name(f"{path.name}.damaged")
        n = 0
        while target.exists():
            n += 1
            target = path.with_name(f"{path.name}.damaged.{n}")
        os.replace(path, target)
        logger.warning("%s is damaged (%s): set aside as %s; %s", path, why, target.name, consequence)
        return target

    def _read_file(self, path: Path) -> pa.Table | None:
        """One table file as :data:`SCHEMA` (extra columns dropped); None if it was damaged
        and set aside; CampaignError for a table of another schema."""
        rerun = "its scenarios count as not run (the next 'pinmpc campaign run' runs them again)"
        try:
            found = pq.read_schema(path)
        except (pa.ArrowInvalid, OSError) as exc:
            self._set_aside(path, str(exc).replace(f"'{path}'", "the file")[:300], rerun)
            return None
        missing = [f.name for f in SCHEMA if f.name not in found.names]
        retyped = [f"{f.name} is {found.field(f.name).type}, expected {f.type}" for f in SCHEMA
                   if f.name in found.names and found.field(f.name).type != f.type]
        if missing or retyped:
            absent = ", ".join(missing[:5]) + (f" and {len(missing) - 5} more" if len(missing) > 5 else "")
            what = "; ".join(([f"no column {absent}"] if missing else []) + retyped[:5])
            raise CampaignError(f"{path}: a results table of another schema ({what}): written by another version "
                                "of pinmpc? read it with that version, or run the campaign into a new directory")
        try:
            return pq.read_table(path, columns=SCHEMA.names).cast(SCHEMA)
        except (pa.ArrowInvalid, OSError) as exc:
            self._set_aside(path, str(exc)[:300], rerun)
            return None

    def append(self, rows: list[dict[str, Any]]) -> Path | None:
        """Write ``rows`` as one new part file (atomic); None if there are none."""
        if not rows:
            return None
        self.create()
        self._count += 1
        name = f"part-{time.time_ns():020d}-{os.getpid()}-{self._count:05d}.parquet"
        table = pa.Table.from_pylist(rows, schema=SCHEMA)
        return _replace_atomic(self.parts / name, lambda tmp: pq.write_table(table, tmp))

    def save_trajectory(self, scenario_id: str, trajectory: dict[str, np.ndarray]) -> Path:
        self.trajectories.mkdir(parents=True, exist_ok=True)
        target = self.trajectories / f"{scenario_id}.npz"

        def write(tmp: Path) -> None:
            with open(tmp, "wb") as fh:  # a file object: np.savez would append .npz to a path
                np.savez(fh, **trajectory)

        return _replace_atomic(target, write)

    def _files(self) -> list[Path]:
        files = [self.table_path] if self.table_path.is_file() else []
        if self.parts.is_dir():
            files += sorted(self.parts.glob("part-*.parquet"))
        return files

    def read(self) -> pa.Table:
        """The table: every finished scenario once, sorted by id. Of several rows of one id
        (a failed scenario run again), the latest 'ok' row wins, else the latest row. A
        damaged file is set aside (see the module docstring)."""
        tables = [t for t in (self._read_file(f) for f in self._files()) if t is not None]
        if not tables:
            return SCHEMA.empty_table()
        table = pa.concat_tables(tables)
        ids = table.column("scenario_id").to_pylist()
        ok = [s == "ok" for s in table.column("status").to_pylist()]
        best: dict[str, int] = {}
        for i, sid in enumerate(ids):  # rows are in the order they were written
            j = best.get(sid)
            if j is None or ok[i] or not ok[j]:
                best[sid] = i
        keep = sorted(best.values(), key=lambda i: ids[i])
        return table.take(pa.array(keep, type=pa.int64()))

    def done_ids(self, *, failed: bool = True) -> set[str]:
        """Ids of the scenarios already recorded; ``failed=False`` leaves out those whose
        row is an error (so that they run again)."""
        table = self.read()
        ids = table.column("scenario_id").to_pylist()
        if failed:
            return set(ids)
        return {sid for sid, st in zip(ids, table.column("status").to_pylist()) if st == "ok"}

    def compact(self) -> pa.Table:
        """Fold every part into results.parquet (atomic), then remove the parts."""
        parts = sorted(self.parts.glob("part-*.parquet")) if self.parts.is_dir() else []
        table = self.read()
        if parts or not self.table_path.is_file():
            self.create()
            _replace_atomic(self.table_path, lambda tmp: pq.write_table(table, tmp))
            for p in parts:
                p.unlink(missing_ok=True)
            logger.info("compacted %d parts into %s (%d rows)", len(parts), self.table_path, table.num_rows)
        return table

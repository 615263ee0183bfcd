"""Campaigns: the spec refused before anything runs, deterministic scenario ids, a table
that holds every scenario once through kills, restarts and failing scenarios, on Dask."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("distributed")
pytest.importorskip("pyarrow")

from mpc.campaign import ResultStore, expand, load_spec, run_campaign  # noqa: E402
from mpc.campaign.store import SCHEMA  # noqa: E402
from pinmpc.cli import main  # noqa: E402

# The installed command, run outside the source tree (whose toolkit has no compiled bridge
# on a clean checkout): as a user runs it.
PINMPC = str(Path(sys.executable).with_name("pinmpc"))
ENV = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MPLBACKEND": "Agg"}

#: Fast scenarios: computed torque on the arm, 0.5 s at 10 ms (about 0.2 s each).
CTC_SPEC = """
name = "ctc-test"
duration = 0.5
[[controllers]]
name = "ctc"
kind = "ctc"
dt = 0.01
[[controllers]]
name = "low-speed"
kind = "low-speed"
dt = 0.01
[grid]
mismatch = [0, 0.2]
noise_std = [0.01]
[draws]
count = 2
"""


def _spec(tmp_path: Path, text: str, name: str = "spec.toml") -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


@pytest.mark.parametrize("change, field", [
    (("kind = \"ctc\"", "kind = \"pid\""), "controllers[0].kind: unknown controller"),
    (("noise_std = [0.01]", "noise_std = [-0.01]"), "grid.noise_std[0]"),
    (("mismatch = [0, 0.2]", "mismatch = []"), "grid.mismatch"),
    (("mismatch = [0, 0.2]", "mismatch = [0, \"heavy\"]"), "grid.mismatch[1]"),
    (("noise_std = [0.01]", "noies_std = [0.01]"), "grid.noies_std"),
    (("duration = 0.5", ""), "duration"),
    (("duration = 0.5", "duration = 0.505"), "duration"),
    (("count = 2", "count = 0"), "draws.count"),
    (("name = \"low-speed\"", "name = \"ctc\""), "controllers[1].name"),
    (("name = \"ctc-test\"", "name = \"ctc-test\"\nproblem = \"pgk6-rest-to-rest\""), "grid.noise_std"),
    (("name = \"ctc-test\"", "name = \"ctc-test\"\nrobots = [\"planar_2dof\", \"no_such_robot\"]"), "robots[1]"),
    (("name = \"ctc-test\"", "name = \"ctc-test\"\nx0 = [0.0, 0.0, 0.0]"), "x0: has 3 entries"),
    (("count = 2", "count = 2\nx0_std = [0.1, 0.1]"), "draws.x0_std: has 2 entries"),
])
def test_a_malformed_spec_is_refused_with_exit_2_naming_the_field(tmp_path, capsys, change, field):
    old, new = change
    assert old in CTC_SPEC
    spec = _spec(tmp_path, CTC_SPEC.replace(old, new, 1))
    out = tmp_path / "out"
    assert main(["campaign", "run", str(spec), "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert f"spec.toml: {field}" in err, err
    assert not out.exists()  # refused before anything ran


def test_scenario_ids_are_deterministic_unique_and_follow_the_settings(tmp_path):
    spec = load_spec(_spec(tmp_path, CTC_SPEC))
    a, b = expand(spec), expand(load_spec(_spec(tmp_path, CTC_SPEC, "again.toml")))
    assert [s.id for s in a] == [s.id for s in b]
    assert len({s.id for s in a}) == len(a) == 2 * 2 * 1 * 2  # controllers x mismatch x noise x draws
    # Without noise or a perturbation a grid point is one deterministic run, not `count` copies.
    quiet = expand(load_spec(_spec(tmp_path, CTC_SPEC.replace("[0.01]", "[0, 0.01]"), "quiet.toml")))
    assert len(quiet) == 2 * 2 * (1 + 2)
    changed = expand(load_spec(_spec(tmp_path, CTC_SPEC.replace("dt = 0.01", "dt = 0.005", 1), "changed.toml")))
    same = {s.id for s in changed} & {s.id for s in a}
    assert same == {s.id for s in a if s.controller["name"] == "low-speed"}


def test_the_store_keeps_each_scenario_once_and_ignores_half_written_files(tmp_path):
    store = ResultStore(tmp_path / "out")
    row = {name: None for name in SCHEMA.names}
    rows = [{**row, "scenario_id": f"id{i}", "status": "ok", "draw": i} for i in range(3)]
    store.append(rows[:2])
    store.append(rows[1:])  # id1 again: a batch recorded twice must not double the row
    (store.parts / ".part-x.parquet.123.tmp").write_bytes(b"PAR1 truncated")  # a kill mid-write
    assert sorted(store.done_ids()) == ["id0", "id1", "id2"]
    table = store.compact()
    assert table.num_rows == 3 and not list(store.parts.glob("part-*.parquet"))
    store.append(rows[:1])  # a crash after a compaction's rename, before its parts were removed
    assert store.read().num_rows == 3


def _table(out: Path):
    return ResultStore(out).read().to_pylist()


def test_a_small_campaign_runs_end_to_end_on_two_local_workers(tmp_path):
    spec = _spec(tmp_path, CTC_SPEC + "[output]\ntrajectories = true\n")
    out = tmp_path / "out"
    cmd = [PINMPC, "campaign", "run", str(spec), "--out", str(out), "--workers", "2",
           "--batch-size", "2", "--no-progress"]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=ENV, cwd=tmp_path, timeout=1200)
    assert proc.returncode == 0, proc.stderr[-3000:]
    rows = _table(out)
    assert len(rows) == 8 and len({r["scenario_id"] for r in rows}) == 8
    assert all(r["status"] == "ok" and r["steps"] == 50 for r in rows), [r["error"] for r in rows]
    assert len({r["worker"] for r in rows}) <= 2
    # A batch is the two draws of one (controller, mismatch): the second reuses the first's controller.
    assert sum(r["controller_cached"] for r in rows if r["draw"] == 1) == 4
    rep = subprocess.run([PINMPC, "campaign", "report", str(out)], capture_output=True,
                         text=True, env=ENV, cwd=tmp_path, timeout=1200)
    assert rep.returncode == 0, rep.stderr[-3000:]
    for name in ("heatmaps.png", "distributions.png", "step_times.png", "summary.json"):
        assert (out / name).stat().st_size > 0
    assert '"scenarios": 8' in (out / "summary.json").read_text()
    trajectories = sorted(p.stem for p in (out / "trajectories").glob("*.npz"))
    assert trajectories == sorted(r["scenario_id"] for r in rows)
    with np.load(out / "trajectories" / f"{trajectories[0]}.npz") as z:
        assert z["x"].shape == (51, 4) and z["u"].shape == (50, 2)
    again = subprocess.run(cmd, capture_output=True, text=True, env=ENV, cwd=tmp_path, timeout=1200)
    assert again.returncode == 0 and "8 already done, 0 run now" in again.stdout


def test_a_stopped_campaign_restarts_with_only_the_missing_scenarios(tmp_path, capsys):
    spec = _spec(tmp_path, CTC_SPEC)
    out = tmp_path / "out"
    args = ["campaign", "run", str(spec), "--out", str(out), "--workers", "2", "--no-progress"]
    assert main([*args, "--limit", "3", "--batch-size", "1"]) == 0
    first = {r["scenario_id"]: r["finished_at"] for r in _table(out)}
    assert len(first) == 3
    assert main(args) == 0
    assert "3 already done, 5 run now" in capsys.readouterr().out
    rows = _table(out)
    assert len(rows) == 8 and len({r["scenario_id"] for r in rows}) == 8
    assert {r["scenario_id"]: r["finished_at"] for r in rows if r["scenario_id"] in first} == first  # not rerun


@pytest.mark.slow
def test_ctrl_c_stops_the_campaign_and_a_restart_runs_only_the_missing_scenarios(tmp_path):
    """A real Ctrl-C: SIGINT to the command's whole process group (the terminal's way, the
    Dask workers included) once a few rows are in; exit 130, then a restart completes the rest."""
    spec = _spec(tmp_path, CTC_SPEC.replace("duration = 0.5", "duration = 1.0").replace("count = 2", "count = 6"))
    out = tmp_path / "out"
    args = [PINMPC, "campaign", "run", str(spec), "--out", str(out), "--workers", "2", "--no-progress",
            "--batch-size", "1"]
    store = ResultStore(out)
    # A terminal's foreground command has SIGINT at its default even when this test runs in the
    # background (where the shell starts it ignored, and the command would rightly keep ignoring it).
    proc = subprocess.Popen(args, cwd=tmp_path, env=ENV, start_new_session=True, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        # The event: two rows stored, or the campaign's end (which fails the test below).
        while proc.poll() is None and (not store.parts.is_dir() or len(store.done_ids()) < 2):
            time.sleep(0.05)
        assert proc.poll() is None, f"the campaign ended before it could be interrupted: {proc.communicate()}"
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=1200)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, err
    done = store.done_ids()
    assert 2 <= len(done) < 24
    rerun = subprocess.run(args, cwd=tmp_path, env=ENV, capture_output=True, text=True, timeout=1200)
    assert rerun.returncode == 0, rerun.stderr
    assert f"24 scenarios: {len(done)} already done, {24 - len(done)} run now" in rerun.stdout
    rows = _table(out)
    assert len(rows) == 24 and len({r["scenario_id"] for r in rows}) == 24
    assert all(r["status"] == "ok" for r in rows), [r["error"] for r in rows]


def test_a_scenario_that_raises_is_recorded_as_failed_and_the_campaign_goes_on(tmp_path, monkeypatch):
    from distributed import Client, LocalCluster

    from mpc.campaign import worker

    build = worker._build_controller

    def flaky(sc, *args):
        if sc.controller["name"] == "low-speed" and sc.mismatch == 0.2:
            raise RuntimeError("injected failure")
        return build(sc, *args)

    monkeypatch.setattr(worker, "_build_controller", flaky)
    worker.clear_cache()
    spec = load_spec(_spec(tmp_path, CTC_SPEC))
    # Threads in this process, so that the patched builder is the one that runs.
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None) as cluster, \
            Client(cluster) as client:
        summary = run_campaign(spec, tmp_path / "out", client=client, batch_size=3)
    worker.clear_cache()
    rows = _table(tmp_path / "out")
    failed = [r for r in rows if r["status"] == "error"]
    assert summary.recorded == len(rows) == 8 and summary.failed == len(failed) == 2
    assert all("injected failure" in r["error"] and not r["success"] for r in failed)
    assert all(r["status"] == "ok" for r in rows if r not in failed)
    # A restart leaves the failed ones alone; --retry-failed runs them (only them) again.
    monkeypatch.setattr(worker, "_build_controller", build)
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None) as cluster, \
            Client(cluster) as client:
        assert run_campaign(spec, tmp_path / "out", client=client).submitted == 0
        again = run_campaign(spec, tmp_path / "out", client=client, retry_failed=True)
    worker.clear_cache()
    assert again.submitted == again.recorded == 2 and again.failed == 0
    rows = _table(tmp_path / "out")
    assert len(rows) == 8 and all(r["status"] == "ok" for r in rows)
    assert ResultStore(tmp_path / "out").compact().num_rows == 8


def test_the_store_prefers_a_retried_scenarios_ok_row(tmp_path):
    store = ResultStore(tmp_path / "out")
    row = {name: None for name in SCHEMA.names}
    store.append([{**row, "scenario_id": "a", "status": "error", "error": "first"},
                  {**row, "scenario_id": "b", "status": "ok"}])
    assert store.done_ids() == {"a", "b"} and store.done_ids(failed=False) == {"b"}
    store.append([{**row, "scenario_id": "a", "status": "error", "error": "second"}])
    assert [r["error"] for r in store.read().to_pylist() if r["scenario_id"] == "a"] == ["second"]
    store.append([{**row, "scenario_id": "a", "status": "ok"}, {**row, "scenario_id": "b", "status": "error"}])
    assert {r["scenario_id"]: r["status"] for r in store.read().to_pylist()} == {"a": "ok", "b": "ok"}


@pytest.mark.slow
def test_a_killed_worker_loses_no_scenario_and_records_none_twice(tmp_path):
    spec = load_spec(_spec(tmp_path, CTC_SPEC.replace("duration = 0.5", "duration = 1.0").replace("count = 2",
                                                                                                "count = 3")))
    killed: list[int] = []

    def kill_a_busy_worker(client, rows):
        if killed:
            return
        busy = [w for w, keys in client.processing().items() if keys]
        if busy:
            pid = client.run(os.getpid, workers=[busy[0]])[busy[0]]
            os.kill(pid, signal.SIGKILL)
            killed.append(pid)

    summary = run_campaign(spec, tmp_path / "out", workers=2, batch_size=1, on_batch=kill_a_busy_worker)
    rows = _table(tmp_path / "out")
    assert killed, "no worker was busy to kill"
    assert len(rows) == summary.total == 12 and len({r["scenario_id"] for r in rows}) == 12
    assert all(r["status"] == "ok" for r in rows), [r["error"] for r in rows]
    with pytest.raises(ProcessLookupError):
        os.kill(killed[0], 0)


def test_a_directory_of_another_campaign_is_refused(tmp_path, capsys):
    out = tmp_path / "out"
    ResultStore(out).write_spec({"name": "someone-else"})
    assert main(["campaign", "run", str(_spec(tmp_path, CTC_SPEC)), "--out", str(out), "--no-progress"]) == 2
    assert "holds campaign 'someone-else'" in capsys.readouterr().err


def test_a_reused_controller_gives_the_same_closed_loop_as_a_fresh_one(tmp_path):
    from mpc.campaign.worker import clear_cache, run_scenario

    spec = load_spec(_spec(tmp_path, """
        name = "reuse"
        duration = 1.0
        x0 = [1.0, 0.5, 0.0, 0.0]
        [[controllers]]
        name = "nmpc"
        kind = "nmpc"
        [grid]
        noise_std = [0.1]
        [draws]
        count = 2
    """))
    first, second = expand(spec)
    clear_cache()
    fresh, x_fresh = run_scenario(first, True)
    clear_cache()
    (other, _), (reused, x_reused) = (run_scenario(sc, True) for sc in (second, first))  # after another run
    clear_cache()
    assert not fresh["controller_cached"] and not other["controller_cached"] and reused["controller_cached"]
    assert fresh["status"] == reused["status"] == "ok" and fresh["final_error"] == reused["final_error"]
    np.testing.assert_array_equal(x_fresh["u"], x_reused["u"])


#: MPC scenarios: the NMPC and the RTI on the arm, a short horizon, two sampling periods.
MPC_SPEC = """
name = "mpc-test"
duration = 0.2
[[controllers]]
name = "nmpc"
kind = "nmpc"
solver = "ipopt"
horizon = 0.3
sampling = 0.1
[[controllers]]
name = "rti"
kind = "rti"
qp = "sparse"
horizon = 0.3
sampling = 0.1
"""


def test_the_worker_builds_its_mpc_controllers_through_the_factory(tmp_path, monkeypatch):
    """A campaign's nmpc and rti controllers come from mpc.presets.make_mpc_controller, on
    the setup's MPC preset at the spec's horizon and sampling; the loop runs what it returns."""
    from mpc.campaign import worker
    from mpc.presets import controllers

    calls = []

    def spy(kind, problem, **kw):
        calls.append((kind, problem, kw))
        return controllers.make_mpc_controller(kind, problem, compile=False, **kw)

    monkeypatch.setattr(worker, "make_mpc_controller", spy)
    worker.clear_cache()
    try:
        rows = [worker.run_scenario(sc)[0] for sc in expand(load_spec(_spec(tmp_path, MPC_SPEC)))]
    finally:
        worker.clear_cache()
    assert [r["status"] for r in rows] == ["ok", "ok"], [r["error"] for r in rows]
    assert [r["steps"] for r in rows] == [2, 2]
    assert [(kind, kw["solver"], kw["qp"]) for kind, _, kw in calls] == [("nmpc", "ipopt", "auto"),
                                                                       ("rti", "auto", "sparse")]
    for _, problem, _ in calls:
        assert problem.steps == 3 and problem.dt == pytest.approx(0.1)


def test_a_campaign_runs_on_the_mujoco_plant_as_on_the_rk4_one(tmp_path, capsys):
    """``simulator = "mujoco"``: the arm's computed-torque scenarios on MuJoCo end where they
    end on toolkit's RK4 plant (the same rigid bodies, integration errors apart); a simulator
    the robot does not offer is refused naming the field."""
    pytest.importorskip("mujoco")
    from mpc.campaign.worker import clear_cache, run_scenario

    base = CTC_SPEC.replace("mismatch = [0, 0.2]", "mismatch = [0.2]").replace("count = 2", "count = 1")
    rows = {}
    for simulator in ("rk4", "mujoco"):
        text = base.replace('name = "ctc-test"', f'name = "ctc-test"\nsimulator = "{simulator}"')
        clear_cache()
        rows[simulator] = [run_scenario(sc)[0] for sc in expand(load_spec(_spec(tmp_path, text)))]
    clear_cache()
    for ours, theirs in zip(rows["mujoco"], rows["rk4"]):
        assert ours["status"] == theirs["status"] == "ok"
        assert ours["final_error"] == pytest.approx(theirs["final_error"], rel=1e-5, abs=1e-8)
    spec = _spec(tmp_path, base.replace('name = "ctc-test"', 'name = "ctc-test"\nsimulator = "tree"'))
    assert main(["campaign", "run", str(spec), "--out", str(tmp_path / "out"), "--no-progress"]) == 2
    assert "spec.toml: simulator: 'tree' is not a plant of planar_2dof (choose rk4, mujoco)" in capsys.readouterr().err

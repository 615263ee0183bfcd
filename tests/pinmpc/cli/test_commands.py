"""The toolkit commands of the ``pinmpc`` CLI."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

PINMPC = str(Path(sys.executable).with_name("pinmpc"))


def run_cli(*args):
    return subprocess.run([PINMPC, *args], capture_output=True, text=True)


def test_robots_lists_bundled_and_example_robot_data():
    r = run_cli("robots")
    assert r.returncode == 0
    assert "planar_2dof" in r.stdout and "ur5" in r.stdout and "panda" in r.stdout


def test_dynamics_prints_and_writes_json(tmp_path):
    out = tmp_path / "dyn.json"
    r = run_cli("dynamics", "planar_2dof", "--q", "-5 -4", "--v", "1 -2", "--json", str(out))
    assert r.returncode == 0, r.stderr
    assert "M(q)" in r.stdout and "G(q)" in r.stdout
    data = json.loads(out.read_text())
    q2 = -4.0
    np.testing.assert_allclose(data["M"], [[200 + 50 * np.cos(q2), 23.5 + 25 * np.cos(q2)], [23.5 + 25 * np.cos(q2), 122.5]], atol=1e-9)
    np.testing.assert_allclose(data["G"][1], 245.25 * np.cos(-9.0), atol=1e-9)


@pytest.mark.slow
def test_solve_rest_to_rest_writes_json_plot_html(tmp_path):
    out = tmp_path / "plan.json"
    r = run_cli("solve", "rest-to-rest", "--objective", "tracking", "--integrator", "rk4", "--steps", "40",
                "--substeps", "2", "--json", str(out), "--plot", str(tmp_path / "p.png"), "--html", str(tmp_path / "a.html"))
    assert r.returncode == 0, r.stderr
    data = json.loads(out.read_text())
    for key in ("objective", "integrator", "steps", "solver", "success", "status", "iterations", "solve_time_s",
                "cost", "T", "t", "x", "u", "replay_terminal_error"):
        assert key in data
    assert data["success"] and data["replay_terminal_error"] < 1e-3
    # The analysis, computed when the plan is written, travels with the JSON.
    assert np.array(data["K"]).shape == (40, 2, 4) and np.array(data["replay_x"]).shape == (41, 4)
    assert np.array(data["feedback_replay_x"]).shape == (41, 4) and data["feedback_replay_terminal_error"] < 1e-3
    assert isinstance(data["feedback_saturated_intervals"], int) and data["substeps_needed"] == 2
    assert data["discretisation_error"] == data["discretisation"]["error"]
    assert data["discretisation"]["too_coarse"] is False and "rk4_substeps_needed" in data
    assert np.allclose(data["x"][-1], [np.pi / 2, 0, 0, 0], atol=1e-6)
    assert (tmp_path / "p.png").stat().st_size > 10_000 and (tmp_path / "a.html").stat().st_size > 10_000


@pytest.mark.slow
def test_solve_warns_when_plan_does_not_replay(tmp_path):
    # Euler N=20 satisfies its own discrete dynamics but misses x_f on the real arm: with
    # the substeps given, the note names the ones needed; without, the solve is refined.
    r = run_cli("solve", "rest-to-rest", "--objective", "tracking", "--integrator", "euler", "--steps", "20",
                "--substeps", "1")
    assert r.returncode == 0, r.stderr
    assert "from x_f" in r.stderr and "--substeps" in r.stderr
    out = tmp_path / "refined.json"
    # --no-compile: the refined NLPs (Euler x 735, x 797) are 80-90 MB of C, never compiled; generating it took 10 s.
    refined = run_cli("solve", "rest-to-rest", "--objective", "tracking", "--integrator", "euler", "--steps", "20",
                      "--no-compile", "--json", str(out))
    data = json.loads(out.read_text())
    assert refined.returncode == 0 and data["extra"]["refined_from"][0]["substeps"] == 1 and data["substeps"] > 1
    ok = run_cli("solve", "rest-to-rest", "--objective", "tracking", "--integrator", "rk4", "--steps", "100")
    assert ok.returncode == 0 and "from x_f" not in ok.stderr


@pytest.mark.slow
def test_solve_failure_exits_1_and_its_outputs_say_failed(tmp_path):
    html, out = tmp_path / "failed.html", tmp_path / "failed.json"
    r = run_cli("solve", "rest-to-rest", "--objective", "tracking", "--horizon", "0.05", "--steps", "10", "--solver",
                "ipopt", "--html", str(html), "--json", str(out))
    assert r.returncode == 1
    assert r.stderr.splitlines()[-1].startswith("pinmpc: error: ipopt ")  # its cause, in one line
    assert "FAILED" in html.read_text()[:5000] and json.loads(out.read_text())["success"] is False


def test_solve_bad_steps_exits_2():
    r = run_cli("solve", "rest-to-rest", "--steps", "0")
    assert r.returncode == 2 and "must be >= 1" in r.stderr


@pytest.mark.slow
def test_mpc_cli_writes_json(tmp_path):
    out = tmp_path / "mpc.json"
    r = run_cli("mpc", "rest-to-rest", "--duration", "2", "--noise-var", "0.01", "--seed", "1", "--json", str(out),
                "--plot", str(tmp_path / "m.png"), "--no-progress")
    assert r.returncode == 0, r.stderr
    data = json.loads(out.read_text())
    for key in ("t", "x", "u", "step_solve_time_s", "final_state", "final_error"):
        assert key in data
    assert len(data["u"]) == 20 and len(data["step_solve_time_s"]) == 20


def test_mpc_cli_bad_noise_exits_2():
    r = run_cli("mpc", "rest-to-rest", "--noise-var", "-1")
    assert r.returncode == 2 and "--noise-var" in r.stderr


# -- the application's conventions (in process) ------------------------------------------------
def _code(argv, capsys=None):
    from pinmpc.cli import main

    try:
        return main(argv)
    except SystemExit as exc:
        return int(exc.code)


def test_verbose_and_version_work_before_and_after_the_subcommand(capsys):
    from pinmpc import __version__

    assert _code(["--version"]) == 0 and __version__ in capsys.readouterr().out
    assert _code(["robots", "--version"]) == 0 and __version__ in capsys.readouterr().out
    assert _code(["-v", "robots"]) == 0 and _code(["robots", "-v"]) == 0
    capsys.readouterr()
    assert _code(["dynamics", "planar_2dof", "--v", "1 0", "-v"]) == 0  # --v is a velocity, not --verbose
    assert "v = [1. 0.]" in capsys.readouterr().out


def test_every_trajectory_command_takes_json_plot_and_html():
    from pinmpc.cli import build_parser

    parser = build_parser()
    for argv in (["simulate", "planar_2dof"], ["solve", "rest-to-rest"], ["mpc", "rest-to-rest"],
                 ["track", "planar_2dof"], ["pgk6", "track"]):
        args = parser.parse_args([*argv, "--json", "a.json", "--plot", "a.png", "--html", "a.html"])
        assert (args.json, args.plot, args.html) == ("a.json", "a.png", "a.html")


@pytest.mark.parametrize("argv, needle", [
    (["mpc", "rest-to-rest", "--qp", "sparse"], "--qp does not apply"),
    (["mpc", "rest-to-rest", "--robot", "ur5", "--seed-settings"], "--seed-settings does not apply"),
    (["mpc", "pgk6-rest-to-rest", "--noise-std", "0.1"], "--noise-std does not apply"),
    (["mpc", "rest-to-rest", "--simulator", "tree"], "--simulator does not apply"),
    (["solve", "rest-to-rest", "--plot", "out.xyz"], "--plot out.xyz: expected a file ending in .png"),
    (["simulate", "planar_2dof", "--fps", "0"], "--fps: must be a positive finite number"),
    (["simulate", "planar_2dof", "--duration", "nan"], "--duration: must be a positive finite number"),
    (["mpc", "rest-to-rest", "--seed", "-1"], "--seed: must be >= 0"),
    (["track", "planar_2dof", "--mismatch-random"], "--mismatch-random needs a relative --mismatch F"),
    (["mpc", "rest-to-rest", "--duration", "0.01"], "--duration (0.01 s) must be a whole number of sampling periods"),
    (["mpc", "rest-to-rest", "--duration", "inf"], "--duration: must be a positive finite number"),
    (["solve", "rest-to-rest", "--steps", "100000"], "the NLP would have 600004 decision variables"),
    (["mpc", "rest-to-rest", "--solver", "rti", "--max-iter", "5"], "--max-iter does not apply"),
    (["mpc", "rest-to-rest", "--solver", "rti", "--max-iter", "10"], "--max-iter does not apply"),
    (["solve", "rest-to-rest", "--max-wall-time", "0"], "--max-wall-time: must be a positive finite number"),
    (["solve", "rest-to-rest", "--max-iter", "0"], "--max-iter: must be >= 1"),
])
def test_options_that_do_not_apply_or_are_out_of_range_exit_2_in_one_line(argv, needle, capsys):
    assert _code(argv) == 2
    err = capsys.readouterr().err
    assert needle in err and err.count("\n") == 1


def test_an_old_option_spelling_warns_once_and_means_the_same(tmp_path, capsys):
    """--noise-var V is the old spelling of --noise-std sqrt(V)."""
    import json

    old, new = tmp_path / "old.json", tmp_path / "new.json"
    common = ["mpc", "rest-to-rest", "--duration", "0.3", "--seed", "3", "--no-progress"]
    assert _code([*common, "--noise-var", "0.04", "--json", str(old)]) == 0
    err = capsys.readouterr().err
    assert err.count("--noise-var is deprecated: use --noise-std") == 1
    assert _code([*common, "--noise-std", "0.2", "--json", str(new)]) == 0
    a, b = json.loads(old.read_text()), json.loads(new.read_text())
    assert a["settings"]["noise_std"] == pytest.approx(0.2)
    np.testing.assert_allclose(a["y"], b["y"], rtol=1e-12)


def test_simulate_writes_json_and_plot(tmp_path):
    import json

    out, png = tmp_path / "free.json", tmp_path / "free.png"
    assert _code(["simulate", "planar_2dof", "--q", "-5 -4", "--duration", "0.5", "--json", str(out),
                  "--plot", str(png)]) == 0
    data = json.loads(out.read_text())
    assert len(data["t"]) == len(data["q"]) == 16 and data["energy_drift_J"] < 1e-3
    assert png.read_bytes()[:4] == b"\x89PNG"


@pytest.mark.slow
def test_mpc_circle_plots_the_frame_path_against_the_circle(tmp_path, monkeypatch):
    from mpc.control import plotting

    saved = []
    real = plotting.save_figure
    monkeypatch.setattr(plotting, "save_figure", lambda fig, *a, **kw: (saved.append(fig), real(fig, *a, **kw))[1])
    out, png = tmp_path / "circle.json", tmp_path / "circle.png"
    assert _code(["mpc", "circle", "--robot", "ur5", "--solver", "rti", "--duration", "1", "--no-progress",
                  "--json", str(out), "--plot", str(png)]) == 0
    data = json.loads(out.read_text())
    (fig,) = saved
    path_ax = next(a for a in fig.axes if a.get_title().startswith("frame path"))
    labels = {ln.get_label(): ln for ln in path_ax.get_lines()}
    assert {"reference", "frame path", "start"} <= set(labels)
    reference = labels["reference"].get_xydata()
    # A quarter of the 0.1 m circle (1 s of 4): the reference's chord, the frame's path on it.
    assert np.linalg.norm(reference[-1] - reference[0]) == pytest.approx(0.1 * np.sqrt(2), rel=1e-3)
    assert np.abs(labels["frame path"].get_xydata() - reference).max() < 1e-2
    error_ax = next(a for a in fig.axes if a.get_title().startswith("task error"))
    assert error_ax.get_lines()[0].get_ydata()[-1] == pytest.approx(data["settings"]["task_error"], rel=1e-6)
    assert "m" in fig.get_suptitle() and png.read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize("argv, kind, settings", [
    ([], "nmpc", {"solver": "auto"}),
    (["--solver", "ipopt"], "nmpc", {"solver": "ipopt"}),
    (["--solver", "rti", "--qp", "sparse", "--offset-free"], "rti", {"qp": "sparse", "offset_free": True}),
    (["--solver", "rti", "--max-wall-time", "0.02"], "rti", {"step_budget_s": 0.02}),
    (["--max-wall-time", "0.02"], "nmpc", {"time_budget": 0.02}),
])
def test_mpc_command_builds_its_controller_through_the_factory(monkeypatch, tmp_path, argv, kind, settings):
    """``pinmpc mpc`` builds its controller with mpc.presets.make_mpc_controller and runs
    the one it returns, on the catalogue's problem at --horizon / --sampling."""
    from mpc.presets import controllers
    from pinmpc.cli import mpc_commands

    calls = []

    def spy(kind_, problem, **kw):
        calls.append((kind_, problem, kw))
        return controllers.make_mpc_controller(kind_, problem, compile=False, **kw)

    monkeypatch.setattr(mpc_commands, "make_mpc_controller", spy)
    out = tmp_path / "loop.json"
    assert _code(["mpc", "rest-to-rest", "--horizon", "0.3", "--sampling", "0.1", "--duration", "0.2",
                  "--no-progress", "--json", str(out), *argv]) == 0
    [(got, problem, kw)] = calls
    assert got == kind and {k: kw[k] for k in settings} == settings
    assert problem.steps == 3 and problem.dt == pytest.approx(0.1)
    data = json.loads(out.read_text())
    assert len(data["u"]) == 2 and data["settings"]["solver"].startswith("rti" if kind == "rti" else "")


def test_outputs_are_checked_before_any_work(tmp_path):
    sim = ("simulate", "planar_2dof", "--q", "-5 -4", "--duration", "0.2")
    same = run_cli(*sim, "--json", str(tmp_path / "a.png"), "--plot", str(tmp_path / "a.png"))
    assert same.returncode == 2 and "the same file as --json" in same.stderr
    assert not (tmp_path / "a.png").exists()
    linked = tmp_path / "link.png"
    linked.symlink_to(tmp_path / "b.png")
    alias = run_cli(*sim, "--plot", str(tmp_path / "b.png"), "--json", str(linked))
    assert alias.returncode == 2 and "--plot" in alias.stderr and "the same file as --json" in alias.stderr
    unwritable = run_cli(*sim, "--json", "/sys/pinmpc-probe/out.json")  # a read-only mount, even for root
    assert unwritable.returncode == 2 and "cannot write in /sys" in unwritable.stderr, unwritable.stderr


def test_outputs_to_a_device_or_stdout_are_written_there_and_a_full_device_fails(tmp_path):
    import stat

    sim = ("simulate", "planar_2dof", "--q", "-5 -4", "--duration", "0.2")
    out = run_cli(*sim, "--json", "-")
    assert out.returncode == 0, out.stderr
    assert '"energy_drift_J"' in out.stdout or "{" in out.stdout
    full = run_cli(*sim, "--json", "/dev/full")
    assert full.returncode == 2 and "No space left on device" in full.stderr
    assert stat.S_ISCHR(Path("/dev/full").stat().st_mode)


def test_a_target_beyond_anything_physical_is_refused_at_once():
    r = run_cli("solve", "rest-to-rest", "--qf", "1e308 0")
    assert r.returncode == 2 and "xf[0] = 1e+308 is beyond any physical state" in r.stderr
    assert "CasADi" not in r.stderr  # never handed to a solver


class _Runaway:
    """The factory's controller with a planted divergence: from its 4th step on, every joint
    at its torque limit (everything else, e.g. its problem and records, is the controller's)."""

    def __init__(self, inner):
        self.inner, self.k = inner, 0

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def reset(self):
        self.inner.reset()
        self.k = 0

    def make_step(self, y):
        u = self.inner.make_step(y)
        self.k += 1
        return u if self.k <= 3 else np.asarray(self.inner.problem.u_max, dtype=np.float64).copy()


def test_mpc_stops_a_planted_divergence_with_exit_1_and_records_why(monkeypatch, tmp_path, capsys):
    from mpc.presets import controllers
    from pinmpc.cli import mpc_commands

    def runaway(kind_, problem, **kw):
        controller, label = controllers.make_mpc_controller(kind_, problem, compile=False, **kw)
        return _Runaway(controller), label

    monkeypatch.setattr(mpc_commands, "make_mpc_controller", runaway)
    out = tmp_path / "loop.json"
    assert _code(["mpc", "rest-to-rest", "--solver", "rti", "--duration", "10", "--no-progress",
                  "--json", str(out)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("pinmpc: error: closed loop stopped at t = ")
    assert "beyond its bound" in err[0]
    data = json.loads(out.read_text())
    k = data["stopped_at_step"]
    assert k >= 3 and data["stop_reason"] in err[0] and len(data["u"]) < 100
    # Independently, from the record's own numbers: the state after step k is beyond a bound.
    x, numbers = np.array(data["x"]), data["settings"]["problem_numbers"]
    inf = np.inf
    q_min = np.array([-inf if b is None else b for b in (numbers["q_min"] or [None] * 2)], dtype=float)
    q_max = np.array([inf if b is None else b for b in (numbers["q_max"] or [None] * 2)], dtype=float)
    v_max = np.array(numbers["v_max"], dtype=float)
    beyond = np.concatenate([np.maximum(q_min - x[k + 1, :2], x[k + 1, :2] - q_max), np.abs(x[k + 1, 2:]) - v_max])
    assert np.any(beyond > 0)


def test_mpc_refuses_a_circle_out_of_reach_before_it_starts():
    r = run_cli("mpc", "circle", "--robot", "ur3", "--radius", "2", "--solver", "rti", "--no-progress")
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "leaves the reach of ur3's frame" in lines[0] and "m too far" in lines[0]
    assert "closed loop" not in r.stdout  # refused before the loop


def test_mpc_on_the_mujoco_plant_reports_its_contacts_and_fails_on_any(monkeypatch, tmp_path, capsys):
    """``--simulator mujoco``: the contacts in the output and the JSON; one contact is a failure (exit 1)."""
    pytest.importorskip("mujoco")
    from mpc.presets import controllers
    from mpc.world.mujoco_plant import MujocoPlant
    from pinmpc.cli import mpc_commands

    monkeypatch.setattr(mpc_commands, "make_mpc_controller",
                        lambda kind, problem, **kw: controllers.make_mpc_controller(kind, problem, compile=False, **kw))
    out = tmp_path / "loop.json"
    argv = ["mpc", "rest-to-rest", "--horizon", "0.3", "--sampling", "0.1", "--duration", "0.2", "--solver", "rti",
            "--simulator", "mujoco", "--no-progress", "--json", str(out)]
    assert _code(argv) == 0
    assert "mujoco plant" in capsys.readouterr().out
    data = json.loads(out.read_text())
    assert data["settings"]["simulator"] == "mujoco" and data["settings"]["contacts"]["contacts"] == 0
    touch = {"step": 1, "time": 0.05, "first": "link2", "second": "box", "depth": 0.002, "kind": "obstacle"}
    monkeypatch.setattr(MujocoPlant, "contact_summary", lambda self: {"contacts": 1, "self": 0, "obstacle": 1,
                                                                      "first": touch, "deepest": touch})
    assert _code(argv) == 1
    captured = capsys.readouterr()
    assert "contacts: 1 (obstacle 1, self 0); first link2-box at t = 0.050 s, deepest 2.0 mm" in captured.out
    assert "the robot touched" in captured.err

"""pinmpc track: options that do not apply, runs that are not a whole number of periods, and
sizes and magnitudes beyond anything physical are refused (exit 2, one line) before any work."""

import pytest

from pinmpc.cli import main


def exit_code(argv):
    """main's exit code, argparse's refusals (SystemExit) included."""
    try:
        return main(argv)
    except SystemExit as exc:
        return exc.code


@pytest.mark.parametrize("args, needle", [
    # Before: accepted and ignored (the quintic has no amplitude).
    (["--amplitude", "0.2"], "pinmpc: error: --amplitude does not apply: only with --reference periodic"),
    (["--reference", "periodic", "--qf", "1,0"], "pinmpc: error: --qf does not apply: only with --reference quintic"),
    (["--integrator", "adaptive", "--substeps", "3"],
     "pinmpc: error: --substeps does not apply: the adaptive integrator chooses its own steps"),
    # Before: ran 2 periods of 0.3 s, a 0.6 s run.
    (["--dt", "0.3", "--duration", "0.5"],
     "pinmpc: error: --duration (0.5 s) must be a whole number of sampling periods (0.3 s)"),
    # Before: an OverflowError traceback.
    (["--duration", "1e308"], "pinmpc: error: --duration = 1e+308 s in sampling periods of 0.001 s would be beyond "
                              "1e308, above the limit of 1e+07"),
    (["--noise-std", "1e308"], "argument --noise-std: must be at most 1000 (a standard deviation), got 1e308"),
    (["--noise-v", "1e308"], "argument --noise-v: must be at most 1000"),
    # Before: accepted; a billion RK4 steps per period.
    (["--substeps", "1000000000"], "argument --substeps: must be at most 10000 (RK4 steps per period)"),
    (["--qf", "9,0"], "pinmpc: error: --qf[0] = 9 is outside the limits [-6.28319, 6.28319] of joint 'joint1' in "
                      "planar_2dof's URDF"),
    (["--reference", "periodic", "--amplitude", "7"], "(--q0 - --amplitude)[0] = -7 is outside the limits"),
    (["--reference", "periodic", "--frequency", "600"], "--frequency 600 Hz: at or above the Nyquist frequency 500 Hz"),
    (["--omega", "4000"], "--omega 4000 rad/s: at or above the Nyquist frequency"),
])
def test_a_track_option_that_cannot_work_is_refused_in_one_line(tmp_path, capsys, args, needle):
    out = tmp_path / "track.json"
    assert exit_code(["track", "planar_2dof", *args, "--json", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and len(err.splitlines()) == 1 and not out.exists()

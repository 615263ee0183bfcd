"""pinmpc simulate and dynamics: sizes and magnitudes beyond anything physical are refused (exit
2, one line naming the option) before anything of that size is allocated or integrated."""

import pytest

from pinmpc.cli import main


def exit_code(argv):
    """main's exit code, argparse's refusals (SystemExit) included."""
    try:
        return main(argv)
    except SystemExit as exc:
        return exc.code


@pytest.mark.parametrize("argv, needle", [
    # Before: accepted; two billion frames allocated.
    (["simulate", "planar_2dof", "--fps", "1e9"], "pinmpc: error: --duration 2 s at --fps 1e+09 in frames would be "
                                                  "2e+09 (about 160 GB), above the limit of 1e+07: lower --fps"),
    # Before: an OverflowError traceback.
    (["simulate", "planar_2dof", "--duration", "1e308"],
     "argument --duration: must be at most 3600 (s of free motion), got 1e308"),
    (["simulate", "planar_2dof", "--q", "1e300,0"], "pinmpc: error: --q[0] = 1e+300 is beyond any physical state"),
    (["dynamics", "planar_2dof", "--v", "0,-1e300"], "pinmpc: error: --v[1] = -1e+300 is beyond any physical state"),
])
def test_a_size_or_magnitude_beyond_anything_physical_is_refused(tmp_path, capsys, argv, needle):
    out = tmp_path / "out.json"
    assert exit_code([*argv, "--json", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and len(err.splitlines()) == 1 and not out.exists()

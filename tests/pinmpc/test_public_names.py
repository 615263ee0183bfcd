"""``import pinmpc``: both libraries' public names, the very same objects, and a version."""

import pinmpc
import mpc
import toolkit


def test_pinmpc_exports_both_libraries():
    assert set(toolkit.__all__) | set(mpc.__all__) | {"__version__"} == set(pinmpc.__all__)
    assert not set(toolkit.__all__) & set(mpc.__all__), "one name, one meaning across the libraries"
    for name in (*toolkit.__all__, *mpc.__all__):
        source = toolkit if name in toolkit.__all__ else mpc
        assert getattr(pinmpc, name) is getattr(source, name)


def test_a_user_needs_no_module_path_for_the_main_flow():
    for name in ("load_robot", "mass_matrix", "Plant", "run_loop", "OptimalControlProblem", "Tracking",
                 "OCPSolver", "solve", "Plan", "NMPC", "RTIController", "run_closed_loop", "run_campaign"):
        assert name in pinmpc.__all__


def test_the_version_is_a_string():
    assert isinstance(pinmpc.__version__, str) and pinmpc.__version__

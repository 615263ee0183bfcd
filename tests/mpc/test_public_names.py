"""mpc's public names: every package's ``__all__`` resolves, and the top-level package
exports the same objects as the packages that define them."""

import importlib
import pkgutil

import pytest

import mpc

SUBPACKAGES = sorted(info.name for info in pkgutil.iter_modules(mpc.__path__, "mpc.") if info.ispkg)


@pytest.mark.parametrize("name", ["mpc", *SUBPACKAGES])
def test_every_declared_name_exists(name):
    package = importlib.import_module(name)
    missing = [n for n in package.__all__ if not hasattr(package, n)]
    assert package.__all__ and not missing
    assert len(set(package.__all__)) == len(package.__all__)


def test_the_top_level_names_are_the_defining_packages_objects():
    for name in mpc.__all__:
        obj = getattr(mpc, name)
        home = getattr(obj, "__module__", None)
        if home is None or not home.startswith("mpc."):
            continue  # constants and re-exported data
        module = importlib.import_module(home)
        assert getattr(module, name) is obj, f"mpc.{name} is not {home}.{name}"


def test_the_flow_is_in_the_package_docstring():
    doc = mpc.__doc__
    for layer in ("formulation", "transcription", "nlp", "rti", "analysis", "control", "campaign"):
        assert layer in doc

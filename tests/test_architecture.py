"""The architecture's rules, checked on the source: layering, module size, no branches on
robot or problem names outside the catalogue, type hints that resolve, a repository that
cites only itself."""

from __future__ import annotations

import ast
import importlib
import importlib.util
import inspect
import pkgutil
import re
import typing
from pathlib import Path

import casadi  # noqa: F401  (loads libcasadi before any extension module that links to it)
import pytest

ROOT = Path(__file__).resolve().parent.parent
LIBRARIES = ("toolkit", "mpc")
PACKAGES = (*LIBRARIES, "pinmpc")
#: Robot and problem names that only the catalogue (and the robot loader's tables) may branch on.
NAMES = {"planar_2dof", "ur5", "ur3", "ur10", "panda", "pgk6", "double_pendulum", "kinova", "rest-to-rest",
         "pgk6-rest-to-rest", "tracking", "lqr", "min-time", "min-time-energy"}
ALLOWED = {"mpc/catalogue.py"}
MAX_LINES = 600


def _sources(packages=PACKAGES):
    for pkg in packages:
        yield from sorted((ROOT / pkg).rglob("*.py"))


def _rel(path: Path) -> str:
    return path.relative_to(ROOT).as_posix()


def _modules(packages=PACKAGES):
    for pkg in packages:
        mod = importlib.import_module(pkg)
        yield mod
        for info in pkgutil.walk_packages(mod.__path__, prefix=f"{pkg}."):
            if info.name.endswith("__main__"):
                continue
            spec = importlib.util.find_spec(info.name)
            if spec is not None and (spec.origin or "").endswith(".so"):
                continue  # compiled extensions: no Python source or hints (their wrappers load them)
            yield importlib.import_module(info.name)


def test_toolkit_does_not_import_mpc_or_the_application():
    offenders = []
    for path in _sources(("toolkit",)):
        for node in ast.walk(ast.parse(path.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                [node.module or ""] if isinstance(node, ast.ImportFrom) and node.level == 0 else []
            offenders += [f"{_rel(path)}: {n}" for n in names if n.split(".")[0] in ("mpc", "pinmpc")]
    assert not offenders


def test_libraries_parse_no_arguments_and_print_nothing():
    offenders = []
    for path in _sources(LIBRARIES):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                names = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module or ""]
                offenders += [f"{_rel(path)}: imports argparse" for n in names if n == "argparse"]
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "print":
                offenders.append(f"{_rel(path)}:{node.lineno}: print")
    assert not offenders


def test_no_library_module_is_above_the_size_limit():
    big = {_rel(p): n for p in _sources(LIBRARIES) if (n := len(p.read_text().splitlines())) > MAX_LINES}
    assert not big


def test_no_branch_on_a_robot_or_problem_name_outside_the_catalogue():
    offenders = []
    for path in _sources():
        if _rel(path) in ALLOWED:
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.If, ast.IfExp, ast.While)):
                test = node.test
            elif isinstance(node, ast.comprehension):
                continue
            else:
                continue
            for sub in ast.walk(test):
                if isinstance(sub, ast.Compare):
                    consts = [c.value for c in ast.walk(sub) if isinstance(c, ast.Constant) and isinstance(c.value, str)]
                    hits = NAMES.intersection(consts)
                    if hits:
                        offenders.append(f"{_rel(path)}:{sub.lineno}: {sorted(hits)}")
    assert not offenders


def test_type_hints_of_every_public_function_resolve():
    broken = []
    for mod in _modules():
        for name, obj in vars(mod).items():
            if name.startswith("_") or getattr(obj, "__module__", None) != mod.__name__:
                continue
            targets = [obj]
            if inspect.isclass(obj):
                targets += [m for n, m in vars(obj).items() if not n.startswith("_") and inspect.isfunction(m)]
            for target in targets:
                if not (inspect.isfunction(target) or inspect.isclass(target)):
                    continue
                try:
                    typing.get_type_hints(target)
                except Exception as exc:  # noqa: BLE001 - any failure is the finding
                    broken.append(f"{mod.__name__}.{getattr(target, '__qualname__', name)}: {exc}")
    assert not broken


@pytest.mark.parametrize("pattern", [r"DESIGN\.md", r"\b[Ii]ssue \d+", r"\(#\d+\)"])
def test_the_repository_cites_only_itself(pattern):
    files = [*(_sources()), *sorted((ROOT / "benchmarks").glob("*.py")), *sorted((ROOT / "docs").glob("*.md")),
             ROOT / "README.md", *sorted((ROOT / "src").rglob("*.[ch]pp")), *sorted((ROOT / "urdf").glob("*.toml")),
             *sorted((ROOT / "notebooks").glob("*.ipynb")), *sorted((ROOT / "tests").glob("*.py"))]
    rx = re.compile(pattern)
    hits = [f"{_rel(p)}:{i}" for p in files if p != Path(__file__)
            for i, line in enumerate(p.read_text().splitlines(), 1) if rx.search(line)]
    assert not hits


def test_a_license_matches_the_declared_one():
    text = (ROOT / "LICENSE").read_text()
    assert "BSD-3-Clause" in (ROOT / "pyproject.toml").read_text()
    assert "Redistribution and use in source and binary forms" in text and "Neither the name" in text


def test_every_citation_of_the_design_notes_names_one_of_its_sections():
    headings = {line.lstrip("#").strip() for line in (ROOT / "docs" / "design.md").read_text().splitlines()
                if line.startswith("#")}
    rx = re.compile(r"design\.md,? section ['\"]([^'\"]+)['\"]")
    files = [*(_sources()), *sorted((ROOT / "urdf").glob("*.toml")), *sorted((ROOT / "docs").glob("*.md")),
             ROOT / "README.md", *sorted((ROOT / "tests").glob("*.py")), *sorted((ROOT / "notebooks").glob("*.ipynb"))]
    cited = {(m.group(1), _rel(p)) for p in files if p != Path(__file__) for m in rx.finditer(p.read_text())}
    assert cited and not {c for c in cited if c[0] not in headings}


def test_every_function_the_architecture_notes_name_exists():
    """'Where each seed equation lives' must point at real code."""
    text = (ROOT / "docs" / "architecture.md").read_text()
    names = set(re.findall(r"`((?:toolkit|mpc|pinmpc)(?:\.\w+)+)`", text))
    missing = []
    for dotted in sorted(names):
        parts = dotted.split(".")
        for cut in range(len(parts), 0, -1):
            try:
                obj = importlib.import_module(".".join(parts[:cut]))
            except ImportError:
                continue
            try:
                for attr in parts[cut:]:
                    obj = getattr(obj, attr)
            except AttributeError:
                missing.append(dotted)
            break
        else:
            missing.append(dotted)
    assert len(names) > 20 and not missing

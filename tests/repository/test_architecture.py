"""The architecture's rules, checked on the source: layering (no import circle, no private
import across modules, each mpc package importing only the layers below it), module size,
public names declared, no branches on robot or problem names outside the catalogue, type
hints that resolve, a repository that cites only itself."""

from __future__ import annotations

import ast
import importlib
import importlib.util
import inspect
import pkgutil
import re
import typing
from pathlib import Path
from typing import Any

import casadi  # noqa: F401  (loads libcasadi before any extension module that links to it)
import pytest

ROOT = Path(__file__).resolve().parents[2]
LIBRARIES = ("toolkit", "mpc")
PACKAGES = (*LIBRARIES, "pinmpc")
#: Robot and problem names that only the catalogue (and the robot loader's tables) may branch on.
NAMES = {"planar_2dof", "ur5", "ur3", "ur10", "panda", "pgk6", "double_pendulum", "kinova", "rest-to-rest",
         "pgk6-rest-to-rest", "tracking", "lqr", "min-time", "min-time-energy"}
ALLOWED = {"mpc/presets/catalogue.py"}
MAX_LINES = 600
#: The packages of mpc, bottom up: each imports only packages of the rows before its own.
MPC_LAYERS = (
    ("exceptions",),
    ("codegen", "formulation", "control", "world"),
    ("transcription",),
    ("analysis",),
    ("nlp", "rti"),
    ("presets",),
    ("campaign",),
)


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


def _module_name(root: Path, path: Path) -> str:
    parts = path.relative_to(root).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _compiled_extension(folder: Path, name: str) -> bool:
    """Whether ``from <folder's package> import name`` takes a compiled extension module (a
    private name that is neither a Python module nor defined by the package's __init__):
    built by CMake, it is absent from a source tree that was never built."""
    init = folder / "__init__.py"
    if not name.startswith("_") or not init.exists() or (folder / f"{name}.py").exists():
        return False
    defined = {t.id for n in ast.parse(init.read_text()).body if isinstance(n, (ast.Assign, ast.AnnAssign))
               for t in (n.targets if isinstance(n, ast.Assign) else [n.target]) if isinstance(t, ast.Name)}
    defined |= {n.name for n in ast.parse(init.read_text()).body if isinstance(n, (ast.FunctionDef, ast.ClassDef))}
    return name not in defined


def import_graph(root: Path = ROOT, packages=PACKAGES) -> dict[str, dict[str, list[tuple[str, int]]]]:
    """module -> {imported module: [(imported name or '', line)]} over every import statement
    of the packages' sources, function-local ones included. ``from pkg import name`` counts
    as an import of the module ``pkg.name`` when that is a module of the tree; compiled
    extensions (``_bridge``, ``_hpipm``, ...) are leaves and are left out."""
    paths = {_module_name(root, p): p for pkg in packages for p in sorted((root / pkg).rglob("*.py"))}
    graph: dict[str, dict[str, list[tuple[str, int]]]] = {}
    for name, path in paths.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        edges = graph.setdefault(name, {})
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                targets = [(a.name, "") for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package.split(".")[: len(package.split(".")) - node.level + 1]
                    module = ".".join(base + ([node.module] if node.module else []))
                else:
                    module = node.module or ""
                targets = []
                for a in node.names:
                    sub = f"{module}.{a.name}"
                    if sub not in paths and _compiled_extension(root.joinpath(*module.split(".")), a.name):
                        continue
                    targets.append((sub, "") if sub in paths else (module, a.name))
            else:
                continue
            for target, imported in targets:
                while target and target not in paths:
                    target = target.rpartition(".")[0]
                if target and target != name:
                    edges.setdefault(target, []).append((imported, node.lineno))
    return graph


def import_cycles(graph: dict[str, dict[str, Any]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, {}):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1 or v in graph.get(v, {}):
                cycles.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return cycles


def test_there_is_no_import_circle():
    cycles = import_cycles(import_graph())
    assert not cycles, "import circles: " + "; ".join(" <-> ".join(c) for c in cycles)


def test_the_circle_check_finds_a_planted_circle(tmp_path):
    pkg = tmp_path / "demo"
    (pkg / "inner").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "inner" / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from demo.inner.b import f\n")
    (pkg / "inner" / "b.py").write_text("def f():\n    from ..a import g  # a function-local import closes it\n")
    (pkg / "c.py").write_text("from demo import a\n")
    assert import_cycles(import_graph(tmp_path, ("demo",))) == [["demo.a", "demo.inner.b"]]


def test_no_module_imports_a_private_name_of_another():
    offenders = [f"{module}:{line}: {target}.{name}" for module, edges in import_graph().items()
                 for target, names in edges.items() for name, line in names
                 if name.startswith("_") and not name.startswith("__")]
    assert not offenders


def test_each_mpc_package_imports_only_the_layers_below_it():
    layer = {pkg: i for i, row in enumerate(MPC_LAYERS) for pkg in row}
    packages = {p.name for p in (ROOT / "mpc").iterdir() if p.is_dir() and (p / "__init__.py").exists()}
    packages |= {p.stem for p in (ROOT / "mpc").glob("*.py") if p.stem != "__init__"}
    assert packages == set(layer), "MPC_LAYERS must name every package and module of mpc"
    upward = []
    for module, edges in import_graph().items():
        parts = module.split(".")
        if parts[0] != "mpc" or len(parts) < 2:
            continue
        for target in edges:
            tparts = target.split(".")
            if tparts[0] == "mpc" and len(tparts) > 1 and tparts[1] != parts[1] \
                    and layer[tparts[1]] >= layer[parts[1]]:
                upward.append(f"{module} -> {target}")
    assert not upward


def test_every_module_declares_its_public_names():
    missing = []
    for path in _sources():
        tree = ast.parse(path.read_text())
        defined = [n.name for n in tree.body if isinstance(n, (ast.FunctionDef, ast.ClassDef))
                   and not n.name.startswith("_")]
        declared = any(isinstance(n, ast.Assign) and any(getattr(t, "id", "") == "__all__" for t in n.targets)
                       for n in tree.body) or any(  # or served on first use by the module's __getattr__
            isinstance(n, ast.FunctionDef) and n.name == "__getattr__" and "__all__" in ast.unparse(n)
            for n in tree.body)
        if (defined or path.name == "__init__.py" and len(tree.body) > 1) and not declared:
            missing.append(_rel(path))
    assert not missing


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
             *sorted((ROOT / "notebooks").glob("*.ipynb")), *sorted((ROOT / "tests").rglob("*.py"))]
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
             ROOT / "README.md", *sorted((ROOT / "tests").rglob("*.py")), *sorted((ROOT / "notebooks").glob("*.ipynb"))]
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


def _architecture_tables() -> list[list[list[str]]]:
    """The markdown tables of docs/architecture.md, as rows of stripped cells (no header rule)."""
    tables, rows = [], []
    for line in [*(ROOT / "docs" / "architecture.md").read_text().splitlines(), ""]:
        text = line.strip()
        if text.startswith("|"):
            if not set(text) <= set("|-: "):
                rows.append([cell.strip() for cell in text.strip("|").split("|")])
        elif rows:
            tables.append(rows)
            rows = []
    return tables


def test_the_architecture_notes_list_every_module_and_nothing_else():
    tables = [t for t in _architecture_tables() if t[0][0] == "module"]
    listed = {row[0].strip("`"): row for t in tables for row in t[1:]}
    tree = {_rel(p) for p in _sources()}
    assert set(listed) == tree, (f"missing: {sorted(tree - set(listed))}, "
                                 f"not in the tree: {sorted(set(listed) - tree)}")
    assert all(len(t[0]) == 2 for t in tables), "a module, and what it is for: nothing counted by hand"
    assert all(row[1] and not row[1].isdigit() for row in listed.values())


def test_the_architecture_notes_draw_the_layers_the_test_enforces():
    table = next(t for t in _architecture_tables() if t[0] == ["layer", "packages"])
    drawn = {int(row[0]): tuple(sorted(p.strip("` ") for p in row[1].split(","))) for row in table[1:]}
    assert drawn == {i: tuple(sorted(row)) for i, row in enumerate(MPC_LAYERS)}


def test_the_tests_mirror_the_packages():
    """tests/<package path>/test_<name>.py for the libraries and the application; tests of
    the repository itself (architecture, README, notebooks, benchmarks) in tests/repository."""
    tests = sorted((ROOT / "tests").rglob("test_*.py"))
    misplaced = [_rel(t) for t in tests if t.parent.relative_to(ROOT / "tests").parts[:1] not in
                 [(p,) for p in (*PACKAGES, "repository")] or
                 t.parent.name != "repository" and not (ROOT / t.parent.relative_to(ROOT / "tests")).is_dir()]
    assert not misplaced, "each test folder must be a package folder of the tree"
    packages = {p.parent.relative_to(ROOT) for pkg in PACKAGES for p in (ROOT / pkg).rglob("__init__.py")}
    untested = sorted(str(p) for p in packages if not any((ROOT / "tests" / p).glob("test_*.py")))
    assert not untested, f"packages without a test folder: {untested}"

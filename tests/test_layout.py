"""The package's layout: layers as folders, no import cycles, one identity for the controllers.

The import graph is read from the source (every ``import`` and ``from ... import``, also those
inside functions; those under ``if TYPE_CHECKING:`` are for the type checker only and left
out), so a lazy import that closes a cycle is found too.
"""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "mobman_pin"

#: The layers in the order the data flows; a module may import its own layer and those before.
LAYERS = [
    ("base", ["mobman_pin", "mobman_pin._lazy", "mobman_pin.defaults", "mobman_pin.exceptions",
              "mobman_pin.io", "mobman_pin.resources", "mobman_pin._core",
              "mobman_pin.schema_base", "mobman_pin.toml_io",
              "mobman_pin._build_info"]),
    ("model", ["mobman_pin.model"]),
    ("robot", ["mobman_pin.robot"]),
    ("plant", ["mobman_pin.plant"]),
    ("control", ["mobman_pin.control"]),
    ("controllers", ["mobman_pin.controllers"]),
    ("sim", ["mobman_pin.sim"]),
    ("results", ["mobman_pin.results"]),
    ("scenarios", ["mobman_pin.scenarios"]),
    ("campaigns", ["mobman_pin.campaigns"]),
    ("figures", ["mobman_pin.figures", "mobman_pin.replay"]),
    # the Gymnasium environment: a scenario's Simulation stepped by a policy, its replay page
    ("gym", ["mobman_pin.gym"]),
    ("cli", ["mobman_pin.cli"]),
]


def _module_files() -> dict[str, Path]:
    """Module name -> file, for the package and the top-level controllers/ (which installs as
    mobman_pin.controllers)."""
    out: dict[str, Path] = {}
    for base, prefix in ((PKG, ["mobman_pin"]), (ROOT / "controllers", ["mobman_pin", "controllers"])):
        for p in base.rglob("*.py"):
            rel = p.relative_to(base).with_suffix("")
            if "controllers" in rel.parts and base == PKG:
                continue  # the symlink to controllers/, read from there
            parts = prefix + list(rel.parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = p
    return out


MODULES = _module_files()


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _imports(name: str, path: Path) -> set[str]:
    """The package modules ``name`` imports at run time."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    is_pkg = path.name == "__init__.py"
    package = name if is_pkg else name.rpartition(".")[0]
    found: set[str] = set()

    def visit(node: ast.AST) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _is_type_checking(child.test):
                for other in child.orelse:
                    visit(other)
                continue
            if isinstance(child, ast.Import):
                for a in child.names:
                    found.add(a.name)
            elif isinstance(child, ast.ImportFrom):
                if child.level:
                    base = package.split(".")[: len(package.split(".")) - (child.level - 1)]
                    mod = ".".join(base + ([child.module] if child.module else []))
                else:
                    mod = child.module or ""
                subs = {f"{mod}.{a.name}" for a in child.names if f"{mod}.{a.name}" in MODULES}
                found.update(subs)  # `from pkg import submodule` imports the submodule
                if len(subs) < len(child.names):  # and names defined in mod itself
                    found.add(mod)
            visit(child)

    visit(tree)
    # the lazy-export tables of package __init__ files name modules as strings
    return {m for m in found if m in MODULES and m != name}


GRAPH = {name: _imports(name, path) for name, path in MODULES.items()}


def _layer(module: str) -> int:
    best, rank = -1, -1
    for i, (_, prefixes) in enumerate(LAYERS):
        for p in prefixes:
            if (module == p or module.startswith(p + ".")) and len(p) > best:
                best, rank = len(p), i
    assert rank >= 0, f"{module} is in no layer of tests/test_layout.py::LAYERS"
    return rank


def test_every_module_is_in_a_layer():
    """The layer table covers every module (a new top-level module must be placed)."""
    for m in MODULES:
        _layer(m)
    assert len(MODULES) > 60  # the walk found the package


def test_no_module_imports_a_later_layer():
    """Lower layers never import higher ones: the tree reads as the data flows."""
    bad = [f"{m} ({LAYERS[_layer(m)][0]}) imports {d} ({LAYERS[_layer(d)][0]})"
           for m, deps in GRAPH.items() for d in sorted(deps)
           if d != "mobman_pin" and _layer(d) > _layer(m)]
    assert not bad, "\n".join(bad)


def test_no_import_cycle():
    """No cycle in the import graph (Tarjan's strongly connected components), lazy imports
    included; the package root is left out (its names are lazy exports)."""
    graph = {m: {d for d in deps if d != "mobman_pin"} for m, deps in GRAPH.items()}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    cycles: list[list[str]] = []
    counter = [0]
    sys.setrecursionlimit(max(10_000, sys.getrecursionlimit()))

    def strong(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                strong(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    for v in graph:
        if v not in index:
            strong(v)
    assert not cycles, f"import cycles: {cycles}"


def test_nothing_imports_the_top_level_controllers_name():
    """Inside the package the built-in controllers are imported as mobman_pin.controllers,
    never as ``controllers`` (which refuses to import: one module identity)."""
    bad = []
    for name, path in MODULES.items():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            mods = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                    [node.module or ""] if isinstance(node, ast.ImportFrom) and not node.level
                    else [])
            bad += [f"{name}:{node.lineno}" for m in mods if m.split(".")[0] == "controllers"]
    assert not bad, bad


#: private modules of the package, imported by the package's own modules on purpose
PRIVATE_MODULES = {"_core", "_build_info", "_engine", "_lazy", "_lapack", "_meshcat"}


def test_no_module_imports_another_modules_private_names():
    """``from mobman_pin.x import _name`` across modules is refused (a private module such as
    ``mobman_pin.sim._engine`` or ``mobman_pin._core`` is the package's own and allowed)."""
    bad = []
    for name, path in MODULES.items():
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if not isinstance(node, ast.ImportFrom) or node.level:
                continue
            mod = node.module or ""
            if not mod.startswith("mobman_pin") or mod == name:
                continue
            bad += [f"{name}:{node.lineno} imports {mod}.{a.name}" for a in node.names
                    if a.name.startswith("_") and not a.name.startswith("__")
                    and a.name not in PRIVATE_MODULES]
    assert not bad, "\n".join(bad)


def _defined_private_names(tree: ast.AST) -> set[str]:
    """The private names a module defines itself: its functions, classes and module-level
    names, the attributes it sets on ``self`` or ``cls``, its ``__slots__`` entries, and the
    names of its parameters and imports."""
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            out.add(node.name)
        elif isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
            out.add(node.id)
        elif (isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store)
              and isinstance(node.value, ast.Name) and node.value.id in ("self", "cls")):
            out.add(node.attr)
        elif isinstance(node, ast.arg):
            out.add(node.arg)
        elif isinstance(node, ast.alias):
            out.add((node.asname or node.name).split(".")[0])
        elif isinstance(node, ast.Assign) and any(
                isinstance(t, ast.Name) and t.id == "__slots__" for t in node.targets):
            out.update(c.value for c in ast.walk(node.value)
                       if isinstance(c, ast.Constant) and isinstance(c.value, str))
    return {n for n in out if n.startswith("_")}


def _outside_names(tree: ast.AST) -> set[str]:
    """Names bound to modules outside the package (``import argparse``): their private
    attributes are the library's business, not a read across the package's modules."""
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update((a.asname or a.name).split(".")[0] for a in node.names
                       if not a.name.startswith("mobman_pin"))
    return out


#: public API names that start with an underscore (a namedtuple's, so as not to clash with
#: its fields)
PUBLIC_UNDERSCORE = {"_replace", "_asdict", "_fields", "_make", "_field_defaults"}


def private_attribute_reads(path: Path) -> list[str]:
    """``x._name`` (and ``getattr(x, "_name")``, ``setattr``, ``hasattr``) in a module where x
    is not ``self`` or ``cls`` and the module does not define ``_name`` itself: an access to
    another module's private attribute, as ``LINE: x._name``."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    own, outside = _defined_private_names(tree), _outside_names(tree)

    def private(name: str) -> bool:
        return (name.startswith("_") and not name.startswith("__") and name not in own
                and name not in PUBLIC_UNDERSCORE)

    bad = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and private(node.attr):
            v = node.value
            if isinstance(v, ast.Name) and (v.id in ("self", "cls") or v.id in outside):
                continue
            bad.append(f"{node.lineno}: {ast.unparse(node)}")
        elif (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
              and node.func.id in ("getattr", "setattr", "hasattr", "delattr")
              and len(node.args) >= 2 and isinstance(node.args[1], ast.Constant)
              and isinstance(node.args[1].value, str) and private(node.args[1].value)):
            bad.append(f"{node.lineno}: {ast.unparse(node)}")
    return sorted(bad, key=lambda b: int(b.partition(":")[0]))


def test_no_module_reads_another_modules_private_attributes():
    """No module reads (or writes) a private attribute of another module's objects, such as
    ``kkt._lu`` or ``drive._idx_motor``: what one module needs of another's objects has a
    public name (``KKTStep.size``, ``CurrentDrive.motor_index``, ``RobustCurrentLoop.s_prev``)."""
    bad = [f"{name}:{line}" for name, path in MODULES.items()
           for line in private_attribute_reads(path)]
    assert not bad, "\n".join(bad)


def test_the_private_attribute_check_can_fail(tmp_path):
    """The check finds a read through another object and through getattr, and leaves alone
    the module's own private names, self/cls and a library module's attributes."""
    f = tmp_path / "m.py"
    f.write_text("import argparse\n"
                 "class A:\n    __slots__ = ('_z',)\n"
                 "    def __init__(self, other):\n        self._x = 1\n"
                 "        self._y = other._lu.shape[0]\n"
                 "        getattr(other, '_mobman_source', None)\n"
                 "        other._x, self._z = 2, argparse._SubParsersAction\n"
                 "def _own(a):\n    return a._own, a._z\n")
    assert private_attribute_reads(f) == ["6: other._lu",
                                          "7: getattr(other, '_mobman_source', None)"]


def test_the_checker_finds_a_cycle(tmp_path):
    """The graph reader sees a cycle closed by an import inside a function (the check above
    can fail)."""
    a, b = tmp_path / "a.py", tmp_path / "b.py"
    a.write_text("from mobman_pin.model import state\n")
    b.write_text("def f():\n    from mobman_pin.model.state import KinematicState\n")
    assert "mobman_pin.model.state" in _imports("x.a", a)
    assert "mobman_pin.model.state" in _imports("x.b", b)
    c = tmp_path / "c.py"
    c.write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n"
                 "    from mobman_pin.cli.main import main\n")
    assert _imports("x.c", c) == set()


def _python(code: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    return subprocess.run([sys.executable, "-c", code], cwd=cwd, capture_output=True, text=True,
                          timeout=120, env=env)


def test_controllers_have_one_module_identity():
    """The built-in controllers are mobman_pin.controllers; from the repository root, the
    top-level controllers/ folder cannot be imported as a second package (it would give a
    second copy of every class)."""
    p = _python("import controllers", ROOT)
    assert p.returncode != 0
    assert "import mobman_pin.controllers" in p.stderr and "Traceback" in p.stderr
    p = _python("import mobman_pin.controllers as c, mobman_pin.controllers.laws as L; "
                "from mobman_pin.controllers.hybrid import HybridController as H; "
                "print(c.HybridController is H, c.__name__, L.__name__)", ROOT)
    assert p.returncode == 0, p.stderr
    assert p.stdout.split() == ["True", "mobman_pin.controllers", "mobman_pin.controllers.laws"]


@pytest.mark.parametrize("how", ["import", "-m"])
def test_importing_the_package_leaves_the_interpreter_alone(tmp_path, how):
    """A user's package whose __init__ imports mobman_pin (run as a module with ``python -m
    userpkg.module`` too) finds sys.excepthook, sys.unraisablehook and the garbage collector as
    they were, and the package's names import."""
    pkg = tmp_path / "userpkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text(
        "import gc, sys\n"
        "BEFORE = (sys.excepthook, sys.unraisablehook, gc.isenabled(), gc.get_freeze_count())\n"
        "import mobman_pin\n"
        "from mobman_pin import load_robot, simulate, MobmanError\n"
        "import mobman_pin.scenarios.runner, mobman_pin.cli.main\n")
    (pkg / "module.py").write_text(
        "import gc, sys\nimport userpkg\n"
        "after = (sys.excepthook, sys.unraisablehook, gc.isenabled(), gc.get_freeze_count())\n"
        "assert after == userpkg.BEFORE, (after, userpkg.BEFORE)\n"
        "assert sys.excepthook is sys.__excepthook__\n"
        "print('unchanged')\n")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    argv = ([sys.executable, "-m", "userpkg.module"] if how == "-m"
            else [sys.executable, "-c", "import userpkg.module"])
    p = subprocess.run(argv, cwd=tmp_path, capture_output=True, text=True, timeout=120, env=env)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == "unchanged"


def test_every_error_and_warning_lives_in_the_exceptions_module():
    """One exceptions module: no other module of the package defines an exception or warning
    class, and every one there derives from MobmanError (warnings from MobmanWarning)."""
    import inspect

    import mobman_pin.exceptions as ex

    elsewhere = []
    for name, path in MODULES.items():
        if name == "mobman_pin.exceptions":
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ClassDef):
                bases = {getattr(b, "id", getattr(b, "attr", "")) for b in node.bases}
                if any(b.endswith(("Error", "Warning", "Exception")) for b in bases):
                    elsewhere.append(f"{name}.{node.name}")
    # a BaseException subclass used as a control-flow signal inside the loop is allowed
    assert set(elsewhere) <= {"mobman_pin.sim.faults.UpdateTimeLimit"}, elsewhere
    classes = [c for _, c in inspect.getmembers(ex, inspect.isclass)
               if issubclass(c, BaseException) and c.__module__ == ex.__name__]
    assert len(classes) > 20
    for c in classes:
        assert issubclass(c, ex.MobmanError), c
        if issubclass(c, Warning):
            assert issubclass(c, ex.MobmanWarning), c


def test_no_package_exports_a_name_its_submodule_has():
    """A package's exported name is never also the name of one of its submodules: once the
    submodule is imported Python sets the package attribute to it, shadowing the export
    (``mobman_pin.campaigns.report`` was both a function and a module)."""
    import importlib

    clashes = []
    for name, path in MODULES.items():
        if path.name != "__init__.py":
            continue
        pkg = importlib.import_module(name)
        subs = {m.rpartition(".")[2] for m in MODULES if m.rpartition(".")[0] == name}
        clashes += [f"{name}.{n}" for n in getattr(pkg, "__all__", ()) if n in subs]
    assert not clashes, clashes

"""The optional extras (issue 21, point 5): the core runs without Dask, pyarrow, pandas and
matplotlib, and every entry point that needs one of them says which ``pip install
'mobman-pin[...]'`` gives it.

A missing package is simulated by ``sys.modules[name] = None`` (``import name`` then raises
ModuleNotFoundError): in this process with ``monkeypatch`` for the functions, in a subprocess
for the commands (one ``error: ...`` line, exit 1, no traceback) and for the core's imports.
"""

from __future__ import annotations

import ast
import os
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from mobman_pin import extras
from mobman_pin.exceptions import MissingExtraError, MobmanError

ROOT = Path(__file__).resolve().parents[1]
OPTIONAL = ("dask", "distributed", "pyarrow", "pandas", "matplotlib", "gymnasium", "cma")
#: Folders whose modules may import an optional package at module level: their package's
#: __init__ checks the extra first (extras.require), so importing them without it raises
#: MissingExtraError naming the extra (tests/test_gym.py::test_import_without_gymnasium_...).
REQUIRING = {"gymnasium": "mobman_pin/gym/"}
CAMPAIGN = ROOT / "scenarios" / "campaigns" / "paper_small.toml"


def _block(monkeypatch: pytest.MonkeyPatch, *modules: str) -> None:
    for m in modules:
        monkeypatch.setitem(sys.modules, m, None)


def _python(code: str, cwd: Path, block: tuple[str, ...] = OPTIONAL, timeout: float = 300
            ) -> subprocess.CompletedProcess:
    """Runs ``code`` in a fresh interpreter in which ``block`` cannot be imported."""
    pre = "import sys\n" + "".join(f"sys.modules[{m!r}] = None\n" for m in block)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    return subprocess.run([sys.executable, "-c", pre + code], cwd=cwd, capture_output=True,
                          text=True, timeout=timeout, env=env)


def _cli(args: list[str], cwd: Path, block: tuple[str, ...] = OPTIONAL
         ) -> subprocess.CompletedProcess:
    return _python(f"from mobman_pin.cli.main import main\nsys.exit(main({args!r}))", cwd, block)


# ---------------------------------------------------------------------------- the helper


def test_require_passes_when_the_modules_import():
    extras.require("campaigns", "pyarrow", what="x")  # the test extra installs every extra
    extras.require(("campaigns", "figures"))
    assert extras.available("campaigns") and extras.available("figures")
    assert extras.missing("json", "math") == {}


def test_require_names_the_extra_and_the_pip_command(monkeypatch):
    _block(monkeypatch, "pyarrow")
    with pytest.raises(MissingExtraError) as ei:
        extras.require("campaigns", what="thing")
    e = ei.value
    assert str(e) == ("thing needs the 'campaigns' extra: pip install 'mobman-pin[campaigns]' "
                      "(not installed: pyarrow)")
    assert isinstance(e, MobmanError) and isinstance(e, ImportError)
    assert e.extras == ["campaigns"] and e.modules == {"pyarrow": "not installed"}
    assert not extras.available("campaigns") and extras.available("figures")


def test_require_names_only_the_missing_extras(monkeypatch):
    _block(monkeypatch, "matplotlib")
    extras.require(("campaigns", "figures"), "pandas", what="x")  # pandas imports
    hints = {"figures": "or pass --no-report"}
    with pytest.raises(MissingExtraError, match=re.escape(
            "x needs the 'figures' extra: pip install 'mobman-pin[figures]' (not installed: "
            "matplotlib); or pass --no-report")):
        extras.require(("campaigns", "figures"), what="x", hints=hints)
    _block(monkeypatch, "pandas")
    with pytest.raises(MissingExtraError, match=re.escape(
            "x needs the 'campaigns' and 'figures' extras: pip install "
            "'mobman-pin[campaigns,figures]' (not installed: pandas, matplotlib)")):
        extras.require(("campaigns", "figures"), what="x", hints=hints)
    with pytest.raises(MissingExtraError) as ei:  # the hint of an extra that is there: none
        extras.require(("campaigns", "figures"), "pandas", what="x", hints=hints)
    assert "--no-report" not in str(ei.value)


def test_a_broken_package_counts_as_missing(tmp_path, monkeypatch):
    """An installed package that raises on import is reported with its error."""
    (tmp_path / "pyarrow").mkdir()
    (tmp_path / "pyarrow" / "__init__.py").write_text("raise ImportError('built for numpy 1')\n")
    monkeypatch.delitem(sys.modules, "pyarrow", raising=False)
    monkeypatch.syspath_prepend(str(tmp_path))
    try:
        with pytest.raises(MissingExtraError, match=r"pyarrow fails to import \(ImportError: "
                                                    r"built for numpy 1\)"):
            extras.require("campaigns", "pyarrow", what="x")
    finally:
        sys.modules.pop("pyarrow", None)  # the real one comes back (monkeypatch restores it)


def test_unknown_extra_or_module():
    with pytest.raises(ValueError, match="unknown extra"):
        extras.require("plots")
    with pytest.raises(ValueError, match="'numpy' is not in the extras"):
        extras.require("figures", "numpy")


def test_the_extras_match_pyproject():
    """pyproject.toml's extras give exactly the modules :data:`extras.EXTRAS` checks; the core
    dependencies have none of them; ``all`` and ``test`` pull in every extra."""
    py = tomllib.loads((ROOT / "pyproject.toml").read_text())
    opt = py["project"]["optional-dependencies"]

    def names(reqs):
        return {re.split(r"[<>=!~;\s]", r, maxsplit=1)[0].lower() for r in reqs}

    dist_to_modules = {"dask[distributed]": ("dask", "distributed")}
    for extra, modules in extras.EXTRAS.items():
        got = tuple(m for d in sorted(names(opt[extra]))
                    for m in dist_to_modules.get(d, (d,)))
        assert sorted(got) == sorted(modules), (extra, opt[extra])
    core = names(py["project"]["dependencies"])
    assert not core & (names(opt["campaigns"]) | names(opt["figures"]) | {"dask", "distributed"})
    everything = f"mobman-pin[{','.join(extras.EXTRAS)}]"
    assert everything in opt["all"] and everything in opt["test"]
    assert "matplotlib" in names(opt["notebook"])  # the notebooks draw figures


def test_no_optional_package_is_imported_at_module_level():
    """Every import of an optional package is inside a function (so that the module imports
    without it); read from the source."""
    bad = []
    for base in (ROOT / "mobman_pin", ROOT / "controllers"):
        for p in base.rglob("*.py"):
            if "controllers" in p.relative_to(base).parts and base.name == "mobman_pin":
                continue  # the symlink
            tree = ast.parse(p.read_text(encoding="utf-8"))
            todo: list[ast.AST] = list(tree.body)
            while todo:  # module level, including under if/try/with, not under def/class
                node = todo.pop()
                if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
                    continue
                if isinstance(node, ast.Import):
                    mods = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom) and not node.level:
                    mods = [node.module or ""]
                else:
                    mods = []
                    todo.extend(ast.iter_child_nodes(node))
                rel = p.relative_to(ROOT).as_posix()
                bad += [f"{rel}:{node.lineno} imports {m}" for m in mods
                        if m.split(".")[0] in OPTIONAL
                        and not rel.startswith(REQUIRING.get(m.split(".")[0], "\0"))]
    assert not bad, "\n".join(bad)


# ------------------------------------------------------------------ functions (this process)


def test_campaign_functions_name_their_extra(tmp_path, monkeypatch):
    import mobman_pin.campaigns.report  # noqa: F401  (the submodule must not shadow an export)
    from mobman_pin import campaigns

    _block(monkeypatch, "pyarrow")
    with pytest.raises(MissingExtraError, match=re.escape(
            "mobman_pin.campaigns.load needs the 'campaigns' extra: pip install "
            "'mobman-pin[campaigns]'")):
        campaigns.load(tmp_path)
    with pytest.raises(MissingExtraError, match=re.escape(
            "mobman_pin.campaigns.write_report needs the 'campaigns' extra")):
        campaigns.write_report(tmp_path)
    with pytest.raises(MissingExtraError, match=re.escape(
            "run_campaign needs the 'campaigns' extra: pip install 'mobman-pin[campaigns]'")):
        campaigns.run_campaign(CAMPAIGN, tmp_path / "c", report=False)
    assert not (tmp_path / "c").exists()  # checked before anything is written


def test_without_matplotlib(tmp_path, monkeypatch):
    from mobman_pin import campaigns
    from mobman_pin.cli.reproduce import reproduce
    from mobman_pin.figures.paper import paper_figures

    _block(monkeypatch, "matplotlib")
    with pytest.raises(MissingExtraError, match=re.escape(
            "paper_figures needs the 'figures' extra: pip install 'mobman-pin[figures]'")):
        paper_figures({"robust": tmp_path}, tmp_path / "figures")
    with pytest.raises(MissingExtraError, match=re.escape(
            "mobman_pin.campaigns.write_report needs the 'figures' extra")):
        campaigns.write_report(tmp_path)
    with pytest.raises(MissingExtraError, match=re.escape(
            "run_campaign needs the 'figures' extra: pip install 'mobman-pin[figures]' "
            "(not installed: matplotlib); or pass report=False")):
        campaigns.run_campaign(CAMPAIGN, tmp_path / "c")
    with pytest.raises(MissingExtraError, match=re.escape(
            "reproduce needs the 'figures' extra: pip install 'mobman-pin[figures]' (not "
            "installed: matplotlib); or pass figures=False")):
        reproduce(tmp_path / "paper", log=None)
    assert not (tmp_path / "paper").exists() and not (tmp_path / "c").exists()


# ---------------------------------------------------------------- commands (a subprocess)


def test_the_core_imports_and_simulates_without_the_extras(tmp_path):
    """Every module but the extras' own imports (mobman_pin.gym needs the gym extra to
    import: tests/test_gym.py); simulate, replay, describe, compose, robots and scenarios run;
    and none of them imported an optional package (also when it is there)."""
    code = f"""
import importlib, pkgutil
import mobman_pin
def walk(path, prefix):
    for info in pkgutil.iter_modules(path, prefix):
        if info.name in ("mobman_pin.gym",) or info.name.endswith("__main__"):
            continue
        yield importlib.import_module(info.name)
        if info.ispkg:
            yield from walk(sys.modules[info.name].__path__, info.name + ".")
assert len(list(walk(mobman_pin.__path__, "mobman_pin."))) > 60
from mobman_pin.cli.main import main
run = {str(tmp_path / "run")!r}
assert main(["simulate", "paper", "--out", run, "--duration", "0.01", "--quiet"]) == 0
assert main(["replay", run, "--out", run + "/replay.html"]) == 0
for args in (["describe"], ["robots"], ["scenarios"],
             ["compose", "ur5", "--out", {str(tmp_path / "ur5.urdf")!r}]):
    assert main(args) == 0, args
print("LOADED", sorted({{n.split(".")[0] for n, m in sys.modules.items() if m is not None}}
                       & set({OPTIONAL!r})))
"""
    for block in (OPTIONAL, ()):
        p = _python(code, tmp_path, block)
        assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-3000:]
        assert "LOADED []" in p.stdout, (block, p.stdout[-500:])
        assert (tmp_path / "run" / "summary.json").is_file()
        assert (tmp_path / "run" / "replay.html").is_file()


@pytest.mark.parametrize("args, block, message", [
    (["campaign", str(CAMPAIGN), "--out", "c"], OPTIONAL,
     "error: mobman campaign needs the 'campaigns' and 'figures' extras: pip install "
     "'mobman-pin[campaigns,figures]' (not installed: dask, distributed, pyarrow, pandas, "
     "matplotlib); or pass --no-report (no summary.md and figures)"),
    (["campaign", str(CAMPAIGN), "--out", "c", "--no-report"], OPTIONAL,
     "error: mobman campaign needs the 'campaigns' extra: pip install 'mobman-pin[campaigns]' "
     "(not installed: dask, distributed, pyarrow, pandas)"),
    (["campaign", str(CAMPAIGN), "--out", "c"], ("matplotlib",),
     "error: mobman campaign needs the 'figures' extra: pip install 'mobman-pin[figures]' "
     "(not installed: matplotlib); or pass --no-report (no summary.md and figures)"),
    (["campaign", str(CAMPAIGN), "--out", "c", "--no-report"], ("distributed",),
     "error: mobman campaign needs the 'campaigns' extra: pip install 'mobman-pin[campaigns]' "
     "(not installed: distributed)"),
    (["reproduce", "--out", "paper"], ("matplotlib",),
     "error: mobman reproduce (Figures 2-10) needs the 'figures' extra: pip install "
     "'mobman-pin[figures]' (not installed: matplotlib); or pass --no-figures"),
])
def test_commands_say_which_extra_to_install(tmp_path, args, block, message):
    p = _cli(args, tmp_path, block)
    assert p.returncode == 1, p.stdout + p.stderr
    assert p.stderr.strip() == message
    assert p.stdout == ""
    assert not (tmp_path / args[args.index("--out") + 1]).exists()  # nothing ran

"""Every command on every scenario (issue 29, point 7): each scenario the project ships or tests,
and every scenario of the README and the docs, through the commands a user types.

For each scenario, as its own processes of the installed console script ``mobman`` (from a
working directory of its own, not the scenario's folder):

* ``mobman describe FILE``;
* ``mobman simulate FILE --duration 1 --out run --quiet``, then ``mobman replay run --out
  r.html``, ``mobman describe run`` (the robot the run folder records) and ``mobman describe
  run/scenario.toml`` (the run folder's copy of the scenario, which must name the same files
  from there: results/rundir.py's scenario_copy);
* ``mobman campaign c.toml --out camp --workers 1 --quiet``: a campaign of 2 samples (the true
  plant's mass scale drawn from 0.95-1.05, 0.3 s per run, every run folder kept) whose
  ``scenario`` is the file, on a one-worker local Dask cluster (as tests/test_campaigns.py);
  then ``mobman replay`` of its first kept run folder. The campaign's report (summary.md and
  figures, ~2.5 s: it reads the results table, whose columns are the same for every robot) is
  written for the shipped and the documented scenarios, ``--no-report`` for the others.

A step fails on a non-zero exit, a ``Traceback`` in its output, a missing output file, or a
campaign run that diverged or raised; the failure shows each failed command, its exit and the
end of its output. ``mobman --help`` and every subcommand's ``--help`` are checked too.

The scenarios (:data:`CASES`):

* shipped: ``scenarios/*.toml`` (the same list as ``mobman scenarios``, tested);
* kept by the tests: ``tests/data/any_robot/*.toml``;
* the README's and the docs' ```` ```toml ```` blocks that are scenarios (they have a
  ``[robot]`` table), found in the text (a block equal to an earlier one as TOML is run once),
  with the files they name (docs/new-robot.md's ``my_arm.urdf``, written by
  tests/test_new_robot.py's ``_arm_urdf``);
* the scenario texts of notebooks/ (new_robot.ipynb's Kinova arm) and benchmarks/
  (bench_any_robot.py's sized Panda), read from those files;
* written by the tests: one of each kind of scenario another test builds, from that test's own
  helpers where it has them (a new arm from its minimal scenario, a robot spec by path, a
  URDF and controller file beside the scenario, the compiled contact's lifting scenarios with
  unilateral contact and friction, sensors, targets, a tight URDF limit, a drifting run, ...).
  Variants that only change a value of a shipped file are covered by that file; bad inputs
  (tests/bad_inputs) must fail and are not here, nor are the scenarios a test only parses or
  loads a robot from, which have no start pose (test_scenarios.py's paper scenario without
  [initial], test_armature_locks.py's TIAGo with nothing locked: both stop with a clear
  "no start pose" message).

The cases run in a module fixture, two at a time (each case's commands one after another);
each case is then its own test, and ``-k`` runs only the cases it selects (``-k baxter``).
"""

from __future__ import annotations

import json
import os
import re
import sys
import time
import tomllib
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from _spawn import Spawner

# under pytest-xdist (make test), this module's tests share one worker: its module fixture runs
# the whole matrix
pytestmark = pytest.mark.xdist_group("command_matrix")

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "scenarios"
ANY_ROBOT = Path(__file__).parent / "data" / "any_robot"
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]

ENV = {**os.environ, "PYTHONUNBUFFERED": "1", "COLUMNS": "100", "OPENBLAS_NUM_THREADS": "1",
       "MPLBACKEND": "Agg"}
_SCRIPT = Path(sys.executable).with_name("mobman")
COMMAND = [str(_SCRIPT)] if _SCRIPT.exists() else [sys.executable, "-m", "mobman_pin.cli"]
TIME_LIMIT = 300.0  # [s] per command, on a loaded 2-core machine (a command takes 0.5-10 s)
SIM_DURATION = "1"  # [s] of `mobman simulate`
CAMPAIGN_DURATION = 0.3  # [s] per campaign run
TAIL = 3000  # [characters] of each output shown for a failed step


# ------------------------------------------------------------------------------ the scenarios

#: what a case writes into its folder: {file name: text}; the scenario is "scenario.toml"
Files = dict[str, str]


@dataclass
class Case:
    """One scenario: a file used where it is (``path``), or files ``make()`` returns, written
    into the case's folder (the scenario as ``scenario.toml``)."""

    name: str
    origin: str
    path: Path | None = None
    make: Callable[[], Files] | None = None
    slow: bool = False  # started first (the whole-body robots)
    doc: bool = False  # a block of the README or the docs
    report: bool = False  # the campaign writes its report (summary.md, figures)
    #: words of the one-paragraph refusal that ``simulate`` must end with (no traceback); the
    #: later commands are not run. For a docs block shown as a step before its fix.
    refuses: str | None = None


def _replace(text: str, old: str, new: str) -> str:
    assert old in text, f"{old!r} is no longer in the text this case derives from"
    return text.replace(old, new, 1)


def _shipped(name: str) -> str:
    return (SHIPPED / f"{name}.toml").read_text(encoding="utf-8")


def toml_blocks(path: Path) -> list[tuple[int, str]]:
    """The ```` ```toml ```` fenced blocks of a markdown file: (line of the fence, text)."""
    text = path.read_text(encoding="utf-8")
    return [(text[:m.start()].count("\n") + 1, m.group(1))
            for m in re.finditer(r"^```toml\n(.*?)^```", text, flags=re.S | re.M)]


def _doc_files(block: str) -> Files:
    """The block, and the files of the docs it names (relative to itself)."""
    files = {"scenario.toml": block}
    if "my_arm.urdf" in block:  # docs/new-robot.md's arm, as tests/test_new_robot.py writes it
        from test_new_robot import _arm_urdf

        files["my_arm.urdf"] = _arm_urdf()
    if "my_controller.py" in block:  # docs/usage.md's MyController, saved as it is printed
        from test_docs import USAGE, _fenced

        files["my_controller.py"] = _fenced(USAGE.read_text(encoding="utf-8"), "python",
                                            "class MyController")
    return files


def _doc_cases() -> list[Case]:
    cases: list[Case] = []
    seen: list[dict] = []
    for doc in DOCS:
        for line, block in toml_blocks(doc):
            if not re.search(r"^\[robot\]", block, flags=re.M):
                continue  # a campaign, or a fragment of a scenario
            data = tomllib.loads(block)
            if data in seen:  # the README's TIAGo dual is docs/new-robot.md's locked one
                continue
            seen.append(data)
            rel = doc.relative_to(ROOT).as_posix()
            # docs/new-robot.md's TIAGo dual before its locks (shown for `mobman describe`):
            # its suspension and caster joints would be drives, past their rated current
            unlocked = "tiago_dual" in block and "locked_prefixes" not in block
            cases.append(Case(f"{rel}:{line}", f"{rel}, the block at line {line}",
                              make=lambda b=block: _doc_files(b), slow="tiago_dual" in block,
                              doc=True, report=True,
                              refuses="does not fit the drives" if unlocked else None))
    return cases


def _minimal_arm(arm: str) -> Callable[[], Files]:
    def make() -> Files:
        from test_auto_robot import minimal_scenario

        return {"scenario.toml": minimal_scenario(arm)}
    return make


def _ur3_move() -> Files:
    from test_any_robot import _UR3

    return {"scenario.toml": _UR3 + '[trajectory]\nbase_x = { kind = "move", by = 0.2, '
                                    'duration = 2.0 }\n'}


def _ur5_armature() -> Files:
    return {"scenario.toml": _replace(_shipped("ur5"), "G_r = 100.0\n", "G_r = 100.0\nJ_m = 1e-5\n")}


def _paper_beside_files() -> Files:
    """tests/test_campaign_faults.py's scenario: the paper robot's URDF and a controller file
    beside the scenario (the controller's hold and kill files do not exist: it runs the robust
    law)."""
    from test_campaign_faults import GATE_PY, URDF

    text = _replace(_shipped("paper"), 'spec = "paper"', 'spec = "paper_robot.urdf"')
    text = _replace(text, '[controller]\nname = "robust"', '[controller]\nname = "gate.py:Gated"')
    return {"scenario.toml": text, "paper_robot.urdf": URDF.read_text(encoding="utf-8"),
            "gate.py": GATE_PY.format(hold="no-hold", kill="no-kill")}


def _lifted(robot: str) -> Callable[[], Files]:
    """tests/test_compiled_contact.py's scenario that lifts the tool off the surface, with a
    unilateral contact and friction."""
    def make() -> Files:
        import test_compiled_contact as cc

        text = {"paper": cc.paper_text, "ur5": cc.ur5_text}[robot]("unilateral = true\n"
                                                                   + cc.FRICTION)
        return {"scenario.toml": text}
    return make


def _paper_sensors() -> Files:
    """The paper scenario with docs/realism.md's [sensors] example (test_realism.py's models)."""
    (block,) = [b for _, b in toml_blocks(ROOT / "docs" / "realism.md") if "[sensors." in b]
    return {"scenario.toml": _shipped("paper") + "\n" + block}


def _paper_targets() -> Files:
    """tests/test_targets.py's [targets] table: a bound changed, one dropped, one added."""
    return {"scenario.toml": _shipped("paper") + '\n[targets.force]\nlimit = 0.02\nafter = 0.5\n'
            'metric = "force_error"\n[targets.rolling]\nenabled = false\n'
            '[targets.peak_voltage]\nmetric = "voltage"\nlimit = 150.0\n'}


def _paper_python_engine() -> Files:
    """tests/test_engines.py's [simulation] engine = "python"."""
    return {"scenario.toml": _replace(_shipped("paper"), "[simulation]\n",
                                      '[simulation]\nengine = "python"\n')}


def _paper_tight_urdf() -> Files:
    """tests/test_faults.py's URDF with a velocity limit the arm passes (a warning)."""
    from mobman_pin.resources import urdf_dir

    urdf = (urdf_dir() / "paper_robot.urdf").read_text(encoding="utf-8")
    i = urdf.index('<joint name="arm_joint1"')
    j = urdf.index("</joint>", i)
    seg = re.sub(r'velocity="[^"]*"', 'velocity="0.05"', urdf[i:j])
    text = _replace(_shipped("paper"), 'spec = "paper"', 'spec = "tight.urdf"')
    text = _replace(text, "[simulation]\n", '[simulation]\nfeasibility = "off"\n')
    return {"scenario.toml": text,
            "tight.urdf": urdf[:i] + seg + urdf[j:]}


def _paper_drift() -> Files:
    """tests/test_faults.py's drifting run (a large disturbance on arm_joint1: a warning)."""
    return {"scenario.toml": _replace(
        _shipped("paper"), '{ joint = "base_x", amplitude = 0.1, omega = 1.0, kind = "sin" },',
        '{ joint = "arm_joint1", amplitude = 300.0, omega = 0.0, phase = 1.5707963267948966, '
        'kind = "sin" },')}


def _notebook_scenario() -> Files:
    """notebooks/new_robot.ipynb's scenario: the ``text = '''...'''`` of its cell with [robot]."""
    nb = json.loads((ROOT / "notebooks" / "new_robot.ipynb").read_text(encoding="utf-8"))
    texts = [m.group(1) for c in nb["cells"] if c["cell_type"] == "code"
             for m in re.finditer(r"text = '''(.*?)'''", "".join(c["source"]), flags=re.S)
             if "[robot]" in m.group(1)]
    assert len(texts) == 1, f"expected one scenario text in the notebook, found {len(texts)}"
    return {"scenario.toml": texts[0]}


def _bench_panda() -> Files:
    """benchmarks/bench_any_robot.py's PANDA: example-robot-data's Panda, sized drives."""
    import ast

    tree = ast.parse((ROOT / "benchmarks" / "bench_any_robot.py").read_text(encoding="utf-8"))
    (value,) = [n.value for n in tree.body if isinstance(n, ast.Assign)
                and [getattr(t, "id", None) for t in n.targets] == ["PANDA"]]
    return {"scenario.toml": ast.literal_eval(value)}


OTHER: list[Case] = [
    Case("notebooks:new_robot", "notebooks/new_robot.ipynb", make=_notebook_scenario),
    Case("benchmarks:panda", "benchmarks/bench_any_robot.py, PANDA", make=_bench_panda),
]

TESTED: list[Case] = [
    *(Case(f"tests:arm-{arm}", "tests/test_auto_robot.py, minimal_scenario", make=_minimal_arm(arm))
      for arm in ("ur3", "ur10", "z1")),
    Case("tests:ur3-move", "tests/test_any_robot.py, _UR3 with a move", make=_ur3_move),
    Case("tests:ur5-armature", "tests/test_armature_locks.py, J_m", make=_ur5_armature),
    Case("tests:paper-urdf-and-controller-beside", "tests/test_campaign_faults.py",
         make=_paper_beside_files),
    Case("tests:paper-lift-unilateral-friction", "tests/test_compiled_contact.py",
         make=_lifted("paper")),
    Case("tests:ur5-lift-unilateral-friction", "tests/test_compiled_contact.py",
         make=_lifted("ur5")),
    Case("tests:paper-sensors", "tests/test_realism.py, docs/realism.md's [sensors]",
         make=_paper_sensors),
    Case("tests:paper-targets", "tests/test_targets.py", make=_paper_targets),
    Case("tests:paper-python-engine", "tests/test_engines.py", make=_paper_python_engine),
    Case("tests:paper-tight-urdf", "tests/test_faults.py, a velocity limit passed",
         make=_paper_tight_urdf),
    Case("tests:paper-drift", "tests/test_faults.py, the drifting run", make=_paper_drift),
]

CASES: list[Case] = [
    *(Case(f"shipped:{p.stem}", f"scenarios/{p.name}", path=p, slow=p.stem == "tiago",
           report=True)
      for p in sorted(SHIPPED.glob("*.toml"))),
    *(Case(f"any_robot:{p.stem}", f"tests/data/any_robot/{p.name}", path=p,
           slow=p.stem in ("talos", "tiago_dual", "baxter"))
      for p in sorted(ANY_ROBOT.glob("*.toml"))),
    *_doc_cases(),
    *OTHER,
    *TESTED,
]


# ------------------------------------------------------------------------------ the commands


@dataclass
class Step:
    """One command of a case and what it did."""

    label: str
    argv: list[str]
    cwd: Path
    returncode: int | None = None
    stdout: str = ""
    stderr: str = ""
    problem: str = ""  # why the step failed ("" when it passed)
    seconds: float = 0.0  # its wall time

    def report(self) -> str:
        def tail(s: str) -> str:
            return ("..." if len(s) > TAIL else "") + s[-TAIL:]
        return (f"[{self.label}] {self.problem}\n$ cd {self.cwd} && {' '.join(self.argv)}\n"
                f"exit {self.returncode} after {self.seconds:.1f} s\n--- stdout\n{tail(self.stdout)}\n"
                f"--- stderr\n{tail(self.stderr)}")


@dataclass
class Outcome:
    case: Case
    steps: list[Step] = field(default_factory=list)

    def failures(self) -> list[Step]:
        return [s for s in self.steps if s.problem]


def _campaign_text(scenario: Path) -> str:
    return (f'name = "matrix"\nscenario = {json.dumps(str(scenario))}\nsamples = 2\nseed = 1\n\n'
            f'[run]\nduration = {CAMPAIGN_DURATION}\nkeep = "all"\n\n'
            "[parameters.plant.true]\n"
            'mass_scale = { kind = "uniform", low = 0.95, high = 1.05 }\n')


def _step(spawner: Spawner, outcome: Outcome, label: str, args: list[str], cwd: Path,
          produces: Path | None = None) -> bool:
    """Runs ``mobman ARGS`` in ``cwd``; records it; True when it passed."""
    step = Step(label, [*COMMAND, *args], cwd)
    outcome.steps.append(step)
    t0 = time.monotonic()
    try:
        p = spawner.run(step.argv, timeout=TIME_LIMIT, cwd=cwd, env=ENV)
    except AssertionError as e:  # still running at the limit (its group is killed)
        step.problem = f"no exit within {TIME_LIMIT:g} s: {e}"
        return False
    finally:
        step.seconds = time.monotonic() - t0
    step.returncode, step.stdout, step.stderr = p.returncode, p.stdout, p.stderr
    if "Traceback" in p.stdout or "Traceback" in p.stderr:
        step.problem = "a traceback"
    elif p.returncode != 0:
        step.problem = f"exit {p.returncode}"
    elif produces is not None and not (produces.exists() and (produces.is_dir()
                                                             or produces.stat().st_size > 0)):
        step.problem = f"exit 0 but no {produces}"
    return not step.problem


def run_case(case: Case, root: Path, spawner: Spawner) -> Outcome:
    """Every command of the matrix on one scenario (in a folder of its own under ``root``)."""
    out = Outcome(case)
    folder = root / re.sub(r"[^A-Za-z0-9_.-]+", "_", case.name)
    work = folder / "work"  # the working directory: not the scenario's folder
    work.mkdir(parents=True)
    if case.path is not None:
        scenario = case.path
    else:
        assert case.make is not None
        src = folder / "scenario"
        src.mkdir()
        try:
            files = case.make()
        except Exception as e:  # the text it derives from changed: this case fails, not all
            import traceback

            out.steps.append(Step("write the scenario", [], folder, problem=f"{e!r}",
                                  stderr=traceback.format_exc()))
            return out
        for name, text in files.items():
            (src / name).write_text(text, encoding="utf-8")
        scenario = src / "scenario.toml"
    _step(spawner, out, "describe", ["describe", str(scenario)], work)
    if case.refuses is not None:
        _step(spawner, out, "simulate", ["simulate", str(scenario), "--duration", SIM_DURATION,
                                         "--out", "run", "--quiet"], work)
        sim = out.steps[-1]
        if sim.problem == "a traceback":
            return out
        text = sim.stdout + sim.stderr
        sim.problem = ("" if sim.returncode == 1 and case.refuses in text
                       and len(text) < 3000 else
                       f"expected a one-paragraph refusal with {case.refuses!r}, exit 1")
        return out
    if _step(spawner, out, "simulate", ["simulate", str(scenario), "--duration", SIM_DURATION,
                                        "--out", "run", "--quiet"], work, work / "run"):
        _step(spawner, out, "replay", ["replay", "run", "--out", "r.html"], work, work / "r.html")
        _step(spawner, out, "describe run", ["describe", "run"], work)
        _step(spawner, out, "describe run copy", ["describe", "run/scenario.toml"], work)
    (work / "c.toml").write_text(_campaign_text(scenario), encoding="utf-8")
    args = ["campaign", "c.toml", "--out", "camp", "--workers", "1", "--quiet",
            *([] if case.report else ["--no-report"])]
    if _step(spawner, out, "campaign", args, work, work / "camp" / "results.parquet"):
        camp = out.steps[-1]
        m = re.search(r"(\d+) diverged or raised", camp.stdout + camp.stderr)
        if m is None or m.group(1) != "0":
            camp.problem = ("runs of the campaign diverged or raised: "
                            + _row_errors(work / "camp" / "results.parquet"))
            return out
        kept = sorted((work / "camp" / "runs").glob("00000-*"))
        if not kept:
            camp.problem = "no kept run folder camp/runs/00000-*"
            return out
        _step(spawner, out, "replay campaign run",
              ["replay", str(kept[0].relative_to(work)), "--out", "c.html"], work,
              work / "c.html")
    return out


def _row_errors(results: Path) -> str:
    """The status and error of each run that did not end ok, from the campaign's table."""
    import pandas as pd

    df = pd.read_parquet(results, columns=["run_id", "status", "error"])
    bad = df[df["status"] != "ok"]
    return "; ".join(f"{r.run_id} {r.status}: {str(r.error)[:600]}" for r in bad.itertuples()) \
        or "(the table has none)"


@pytest.fixture(scope="module")
def outcomes(request, tmp_path_factory) -> dict[str, Outcome]:
    """Every selected case's outcome (``-k`` selects cases), two cases at a time (the slow ones
    first)."""
    root = tmp_path_factory.mktemp("matrix")
    spawner = Spawner()
    chosen = {item.callspec.params["case"].name for item in request.session.items
              if getattr(item, "module", None) is sys.modules[__name__]
              and "case" in getattr(getattr(item, "callspec", None), "params", {})}
    order = sorted((c for c in CASES if c.name in chosen), key=lambda c: not c.slow)
    try:
        with ThreadPoolExecutor(max_workers=2) as pool:
            done = list(pool.map(lambda c: run_case(c, root, spawner), order))
    finally:
        spawner.close()
    # the wall time of each step, slowest first (to see where the matrix spends its time)
    steps = sorted(((s.seconds, o.case.name, s.label) for o in done for s in o.steps),
                   reverse=True)
    (root / "timings.txt").write_text("".join(f"{t:7.1f} s  {n}  {lbl}\n" for t, n, lbl in steps))
    return {o.case.name: o for o in done}


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_every_command_runs(case: Case, outcomes: dict[str, Outcome]):
    o = outcomes[case.name]
    bad = o.failures()
    assert not bad, (f"{case.name} ({case.origin}): {len(bad)} of {len(o.steps)} commands "
                     f"failed\n\n" + "\n\n".join(s.report() for s in bad))
    assert [s.label for s in o.steps] == (["describe", "simulate"] if case.refuses else [
        "describe", "simulate", "replay", "describe run", "describe run copy", "campaign",
        "replay campaign run"])


def test_the_matrix_covers_the_shipped_and_documented_scenarios(spawn):
    """`mobman scenarios` lists exactly the shipped files the matrix runs, and every scenario
    block of the README and the docs (those with a [robot] table) is a case."""
    p = spawn.run([*COMMAND, "scenarios"], env=ENV)
    assert p.returncode == 0 and "Traceback" not in p.stderr, p.stderr
    listed = set(re.findall(r"^  (\S+)$", p.stdout, flags=re.M))
    assert listed == {c.name.split(":", 1)[1] for c in CASES if c.name.startswith("shipped:")}
    assert len(listed) >= 4
    blocks = [tomllib.loads(b) for doc in DOCS for _, b in toml_blocks(doc)
              if re.search(r"^\[robot\]", b, flags=re.M)]
    assert len(blocks) >= 5  # README's TIAGo dual, docs/new-robot.md's four
    covered = [tomllib.loads(c.make()["scenario.toml"]) for c in CASES if c.doc and c.make]
    assert blocks and all(b in covered for b in blocks)


def _subcommands() -> list[str]:
    import argparse

    from mobman_pin.cli.main import build_parser

    (sub,) = [a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction)]
    return sorted(sub.choices)


def test_every_help_runs():
    """`mobman --help` and each subcommand's --help: exit 0, a usage line, no traceback."""
    names = _subcommands()
    assert {"simulate", "replay", "describe", "campaign", "scenarios"} <= set(names)
    spawner = Spawner()
    try:
        with ThreadPoolExecutor(max_workers=2) as pool:
            done = list(pool.map(lambda a: (a, spawner.run([*COMMAND, *a, "--help"], env=ENV)),
                                 [[], *([n] for n in names)]))
    finally:
        spawner.close()
    bad = [f"$ mobman {' '.join(a)} --help: exit {p.returncode}\n{p.stdout[-TAIL:]}\n"
           f"{p.stderr[-TAIL:]}" for a, p in done
           if p.returncode != 0 or "Traceback" in p.stdout + p.stderr
           or not p.stdout.startswith("usage: mobman")]
    assert not bad, "\n\n".join(bad)


def test_toml_blocks_are_found(tmp_path):
    """The block finder returns each fenced toml block with its fence's line."""
    md = tmp_path / "x.md"
    md.write_text("# t\n\n```toml\n[robot]\nspec = 'paper'\n```\ntext\n```sh\nls\n```\n"
                  "```toml\na = 1\n```\n")
    assert toml_blocks(md) == [(3, "[robot]\nspec = 'paper'\n"), (11, "a = 1\n")]


"""The corpus of bad inputs (tests/bad_inputs/): every case through the CLI in a subprocess.

Each file is one case. Its header comment says what is wrong (``bad input:``), what must happen
(``must:``), the words the error message must contain (``expect:``, ``|``-separated, case-
insensitive), and optionally the command line (``args:``, with ``{file}`` the case file and
``{tmp}`` a fresh folder; a URDF case writes ``++strict`` for ``--strict``, as an XML comment
cannot hold ``--``) and a set-up (``setup:``, see :func:`prepare`). Defaults: a ``.toml`` file is run with
``mobman simulate {file} --out {tmp}/run --quiet``, a ``.urdf`` file with ``mobman describe {file}``.

Every case must: exit non-zero, print a short message (one paragraph, no traceback) that
contains the expected words, and end within :data:`TIME_LIMIT` seconds (the cases that would
start a long run check that the error comes before it). The cases run in a module fixture, two
at a time, each as its own process of the installed console script ``mobman`` (the command a
user types; ``python -m mobman_pin.cli`` where no script is installed); each case is then its
own test.
"""

from __future__ import annotations

import os
import shlex
import subprocess
import sys
import zipfile
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

# under pytest-xdist (make test), this module's tests share one worker:
# its module fixture runs the whole corpus
pytestmark = pytest.mark.xdist_group("bad_inputs")

CORPUS = Path(__file__).parent / "bad_inputs"
CASES = sorted(p for p in CORPUS.iterdir() if p.suffix in (".toml", ".urdf", ".cli"))
TIME_LIMIT = 30.0  # [s] per case, on a loaded 2-core machine (a case fails fast: ~0.3-1 s)
MAX_MESSAGE = 1500  # [characters] of stderr


@dataclass
class Case:
    path: Path
    what: str
    must: str
    expect: list[str]
    args: list[str]
    setup: str
    path_tmp: Path = Path(".")  # the case's own folder (its working directory)


def _header(path: Path) -> dict[str, str]:
    """The ``key: value`` lines of a case file's top comment."""
    text = path.read_bytes().decode("utf-8", errors="replace")
    out: dict[str, str] = {}
    for line in text.splitlines()[:12]:
        s = line.strip().lstrip("#").strip()
        if s.startswith("<!--"):
            s = s[4:].strip()
        for key in ("bad input", "must", "expect", "args", "setup"):
            if s.startswith(key + ":"):
                out[key] = s[len(key) + 1:].strip()
    return out


def parse_case(path: Path, tmp: Path) -> Case:
    h = _header(path)
    assert {"bad input", "must", "expect"} <= h.keys(), f"{path.name}: incomplete header {h}"
    default = {".toml": "simulate {file} --out {tmp}/run --quiet", ".urdf": "describe {file}"}
    args = h.get("args") or default[path.suffix]
    fmt = {"file": str(path), "tmp": str(tmp)}
    # an XML comment cannot hold "--": the URDF cases write options as ++option
    argv = ["--" + a[2:] if a.startswith("++") else a.format(**fmt) for a in shlex.split(args)]
    return Case(path, h["bad input"], h["must"],
                [w.strip() for w in h["expect"].split("|") if w.strip()],
                argv, h.get("setup", "").format(**fmt), tmp)


def _fake_run(folder: Path, options: dict[str, str]) -> None:
    """A run folder of the paper robot with a broken part (npz=truncated|garbage|missing,
    summary=bad)."""
    folder.mkdir(parents=True)
    summary = '{"robot": "paper"}' if options.get("summary") != "bad" else '{"robot": "pap'
    (folder / "summary.json").write_text(summary)
    npz = folder / "trajectory.npz"
    kind = options.get("npz", "ok")
    if kind == "missing":
        return
    if kind == "garbage":
        npz.write_bytes(np.random.default_rng(0).bytes(5000))
        return
    t = np.linspace(0, 1, 50)
    np.savez_compressed(npz, t=t, q=np.zeros((50, 7)), lambda_h=np.zeros((50, 1)))
    if kind == "truncated":
        data = npz.read_bytes()
        npz.write_bytes(data[: len(data) // 2])


def prepare(case: Case, tmp: Path) -> None:
    """Does a case's ``setup:`` (file PATH | dir PATH | run PATH [npz=..] [summary=..] |
    link PATH TARGET, a symbolic link)."""
    if not case.setup:
        return
    what, target, *rest = shlex.split(case.setup)
    p = Path(target)
    if what == "file":
        p.write_text("not a folder\n")
    elif what == "dir":
        p.mkdir(parents=True)
    elif what == "run":
        _fake_run(p, dict(r.split("=", 1) for r in rest))
    elif what == "link":
        p.symlink_to(rest[0])
    else:  # pragma: no cover - a corpus error
        raise ValueError(f"{case.path.name}: unknown setup {case.setup!r}")


@dataclass
class Outcome:
    case: Case
    returncode: int | None
    stdout: str
    stderr: str


ENV = {**os.environ, "PYTHONUNBUFFERED": "1", "COLUMNS": "100", "OPENBLAS_NUM_THREADS": "1"}
_SCRIPT = Path(sys.executable).with_name("mobman")
COMMAND = [str(_SCRIPT)] if _SCRIPT.exists() else [sys.executable, "-m", "mobman_pin.cli"]


def _case(path: Path, root: Path) -> Case:
    tmp = root / path.stem
    tmp.mkdir()
    case = parse_case(path, tmp)
    prepare(case, tmp)
    return case


def _run(case: Case) -> Outcome:
    """A case as its own ``mobman`` process (subprocess.run kills it at the time limit)."""
    try:
        p = subprocess.run([*COMMAND, *case.args], cwd=case.path_tmp, capture_output=True,
                           text=True, timeout=TIME_LIMIT, env=ENV)
    except subprocess.TimeoutExpired as e:
        return Outcome(case, None, str(e.stdout or ""), str(e.stderr or ""))
    return Outcome(case, p.returncode, p.stdout, p.stderr)


@pytest.fixture(scope="module")
def outcomes(tmp_path_factory) -> dict[str, Outcome]:
    """Every case's outcome, two processes at a time."""
    root = tmp_path_factory.mktemp("bad_inputs")
    cases = [_case(p, root) for p in CASES]
    with ThreadPoolExecutor(max_workers=2) as pool:
        return {o.case.path.name: o for o in pool.map(_run, cases)}


def test_corpus_is_broad():
    """The corpus covers every scenario section, URDFs, replays and the CLI."""
    names = [p.name for p in CASES]
    for prefix in ("sc_robot", "sc_contact", "sc_coordinates", "sc_trajectory", "sc_force",
                   "sc_initial", "sc_controller", "sc_gain", "sc_plant", "sc_disturbance",
                   "sc_simulation", "urdf_", "cli_replay", "cli_out"):
        assert sum(n.startswith(prefix) for n in names) >= 1, prefix
    for kind in ("type", "nonfinite", "range"):
        assert sum(n.endswith(f"_{kind}.toml") for n in names) >= 10, kind
    assert len(CASES) >= 150


@pytest.mark.parametrize("path", CASES, ids=[p.name for p in CASES])
def test_bad_input(path: Path, outcomes: dict[str, Outcome]):
    o = outcomes[path.name]
    c = o.case
    where = f"{path.name} ({c.what}; must: {c.must})\nstdout: {o.stdout[-800:]}\nstderr: {o.stderr}"
    assert o.returncode is not None, f"no answer within {TIME_LIMIT} s: {where}"
    assert o.returncode != 0, f"accepted: {where}"
    assert "Traceback" not in o.stderr and "Traceback" not in o.stdout, where
    msg = o.stderr.strip()
    assert msg, f"no message on stderr: {where}"
    assert len(msg) <= MAX_MESSAGE, f"message too long: {where}"
    assert "\n\n" not in msg, f"more than one paragraph: {where}"
    low = msg.lower()
    missing = [w for w in c.expect if w.lower() not in low]
    assert not missing, f"the message lacks {missing}: {where}"


def test_corpus_base_scenario_is_valid(tmp_path):
    """The scenario the .toml cases derive from is itself valid: each case fails for its own
    fault (the base is sc_required_key_typo.toml with the typo undone)."""
    from mobman_pin.scenarios import parse_scenario

    text = (CORPUS / "sc_required_key_typo.toml").read_text(encoding="utf-8")
    assert "duraton = " in text
    sc = parse_scenario(text.replace("duraton = ", "duration = "), path=tmp_path / "x.toml")
    assert sc.simulation.duration == pytest.approx(0.2)


def test_fake_truncated_run_is_a_bad_zip(tmp_path):
    """The replay cases' truncated trajectory.npz is what numpy cannot read (the raw error the
    CLI must turn into a message)."""
    _fake_run(tmp_path / "r", {"npz": "truncated"})
    with pytest.raises((zipfile.BadZipFile, ValueError, OSError, EOFError)):
        dict(np.load(tmp_path / "r" / "trajectory.npz"))

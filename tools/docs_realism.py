"""docs/realism.md's tables, written from the stored realism study (a repository tool).

``benchmarks/realism_study.py`` runs the study; ``tools/make_results.py`` stores its results with
their provenance (the commit, whether the tree was clean, the machine and its load) in
:data:`DATA`. Each table of the study in docs/realism.md sits in a block that cog (cogapp)
writes from that file, with the study's own table functions::

    <!-- [[[cog realism("force_noise") ]]] -->
    ... the table ...
    <!-- [[[end]]] -->

Regenerate them, or check that they match the stored data::

    .venv/bin/python tools/docs_realism.py            # rewrites the blocks
    .venv/bin/python tools/docs_realism.py --check    # exit 1 if one differs
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import re
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from types import ModuleType
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "realism.md"
DATA = ROOT / "docs" / "data" / "realism" / "results.json"

#: A generated block: its name and its text between the markers.
BLOCK = re.compile(r'<!-- \[\[\[cog realism\("(?P<name>[a-z0-9_-]+)"\) \]\]\] -->\n'
                   r"(?P<body>.*?)<!-- \[\[\[end\]\]\] -->", re.S)


def study() -> ModuleType:
    """benchmarks/realism_study.py, imported as the module ``realism_study``."""
    if "realism_study" not in sys.modules:
        spec = importlib.util.spec_from_file_location(
            "realism_study", ROOT / "benchmarks" / "realism_study.py")
        assert spec is not None and spec.loader is not None
        mod = importlib.util.module_from_spec(spec)
        sys.modules["realism_study"] = mod
        spec.loader.exec_module(mod)
    return sys.modules["realism_study"]


def load(path: Path = DATA) -> dict[str, Any]:
    """The stored study: ``{"provenance": ..., "meta": ..., "results": [...]}``."""
    return json.loads(path.read_text(encoding="utf-8"))


def _record(data: dict[str, Any]) -> str:
    """The run's record: how many runs, how long, where, at which commit."""
    meta, prov = data["meta"], data.get("provenance", {})
    load = prov.get("load_before"), prov.get("load_after")
    clean = {True: "a clean tree", False: "a tree with uncommitted changes"}.get(
        prov.get("clean"), "a tree of unknown state")
    return (f"{meta['runs']} runs of {meta['duration_s']:g} s on the {meta['engine']} engine in "
            f"{meta['wall_s']:.0f} s, {meta['jobs']} processes, on {meta['machine']} at a load "
            f"average of {_num(load[0])} before and {_num(load[1])} after; commit "
            f"`{str(prov.get('commit', '?'))[:12]}` ({clean}), {prov.get('date', '?')}.\n")


def _num(x: Any) -> str:
    """A load average (the 1-minute one of a (1, 5, 15) list) with one decimal, or "?"."""
    if isinstance(x, list | tuple):
        x = x[0] if x else None
    return "?" if x is None else f"{float(x):.1f}"


def tables() -> dict[str, Callable[[dict[str, Any]], str]]:
    """Block name -> its text from the stored study."""
    s = study()
    counts = [v for v in s.ENCODER_COUNTS if v]
    out: dict[str, Callable[[dict[str, Any]], str]] = {"record": _record}
    for factor, values in (("force_noise", s.FORCE_NOISE), ("encoder_counts", s.ENCODER_COUNTS),
                           ("encoder_counts_joint", s.ENCODER_COUNTS), ("delay", s.DELAYS),
                           ("recovery", list(s.RECOVERY))):
        out[factor] = (lambda f, v: lambda d: s.table(d["results"], f, v) + "\n")(factor, values)
    for factor in ("encoder_counts", "encoder_counts_joint"):
        out[f"pose_{factor}"] = (lambda f: lambda d: s.pose_table(d["results"], f, counts)
                                 + "\n")(factor)
    return out


def regenerate(text: str, data: dict[str, Any], where: str = "text") -> str:
    """The text with each block written anew from ``data`` (through cogapp).

    Raises:
        KeyError: A block names no table of :func:`tables`.
    """
    from cogapp import Cog

    made = tables()
    for m in BLOCK.finditer(text):
        if m.group("name") not in made:
            raise KeyError(f"{where}: block {m.group('name')!r} names no table; the tables are "
                           f"{sorted(made)}")

    def realism(name: str) -> None:
        import cog  # the module cogapp gives the block's code while it runs

        cog.out(made[name](data))

    c = Cog()
    c.options.defines = {"realism": realism}
    return c.process_string(text, fname=where)


def main(argv: Sequence[str] | None = None) -> int:
    """Rewrites (or ``--check``s) docs/realism.md's blocks; returns the exit code."""
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--check", action="store_true", help="exit 1 if a block differs")
    args = ap.parse_args(argv)
    old = DOC.read_text(encoding="utf-8")
    new = regenerate(old, load(), str(DOC))
    if args.check:
        if new != old:
            print(f"{DOC}: a block differs from {DATA}; regenerate: .venv/bin/python "
                  f"tools/docs_realism.py", file=sys.stderr)
            return 1
        return 0
    if new != old:
        from mobman_pin.io import atomic_write_text

        atomic_write_text(DOC, new)
        print(f"rewrote {DOC}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

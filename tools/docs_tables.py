"""The measured tables of docs/realism.md and docs/performance.md, written from stored data.

A repository tool. ``tools/make_results.py`` runs the studies and stores their results with their
provenance (the commit, whether the tree was clean, the machine and its load): the realism study
(``benchmarks/realism_study.py``) in :data:`REALISM`, the robots' benchmark
(``benchmarks/bench_any_robot.py``) in :data:`ROBOTS`, the engines' benchmarks
(``benchmarks/bench_engines.py`` and ``bench_one_engine.py``, ``--json``) in :data:`ENGINES`,
the residual-policy example (``examples/residual_cma.py --record``) in :data:`GYM`.
Each table sits in a block that cog
(cogapp) writes from that data, with the study's own table functions::

    <!-- [[[cog realism("force_noise") ]]] -->      (docs/realism.md)
    <!-- [[[cog robots("table") ]]] -->             (docs/performance.md)
    <!-- [[[cog engines("table") ]]] -->            (docs/performance.md)
    <!-- [[[cog erd("table") ]]] -->                (docs/new-robot.md)
    <!-- [[[cog gym("result") ]]] -->               (docs/gym.md)
    ... the table ...
    <!-- [[[end]]] -->

Regenerate them, or check that they match the stored data::

    .venv/bin/python tools/docs_tables.py            # rewrites the blocks
    .venv/bin/python tools/docs_tables.py --check    # exit 1 if one differs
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
REALISM = ROOT / "docs" / "data" / "realism" / "results.json"
ROBOTS = ROOT / "docs" / "data" / "any_robot.json"
ENGINES = ROOT / "docs" / "data" / "engines.json"
ERD = ROOT / "docs" / "data" / "erd.json"
GYM = ROOT / "docs" / "data" / "gym_residual.json"
#: The files whose blocks are written here.
DOC_FILES = (ROOT / "docs" / "realism.md", ROOT / "docs" / "performance.md",
             ROOT / "docs" / "new-robot.md", ROOT / "docs" / "gym.md")

#: A generated block: its source (realism, robots, engines, erd), its name and its text between the markers.
BLOCK = re.compile(r'<!-- \[\[\[cog (?P<kind>realism|robots|engines|erd|gym)'
                   r'\("(?P<name>[a-z0-9_-]+)"\) \]\]\] -->\n'
                   r"(?P<body>.*?)<!-- \[\[\[end\]\]\] -->", re.S)

Table = Callable[[dict[str, Any]], str]


def _module(name: str) -> ModuleType:
    """benchmarks/NAME.py, imported as the module NAME."""
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / f"{name}.py")
        assert spec is not None and spec.loader is not None
        mod = importlib.util.module_from_spec(spec)
        sys.modules[name] = mod
        spec.loader.exec_module(mod)
    return sys.modules[name]


def load() -> dict[str, dict[str, Any]]:
    """The stored data of each source: ``{"realism": ..., "robots": ..., "engines": ...}``."""
    return {kind: json.loads(path.read_text(encoding="utf-8"))
            for kind, path in (("realism", REALISM), ("robots", ROBOTS), ("engines", ENGINES),
                               ("erd", ERD), ("gym", GYM))
            if path.is_file()}


def _num(x: Any) -> str:
    """A load average (the 1-minute one of a (1, 5, 15) list) with one decimal, or "?"."""
    if isinstance(x, list | tuple):
        x = x[0] if x else None
    return "?" if x is None else f"{float(x):.1f}"


def provenance_line(prov: dict[str, Any]) -> str:
    """Where a stored result was made: the machine, its load, the commit and its state."""
    clean = {True: "a clean tree", False: "a tree with uncommitted changes"}.get(
        prov.get("clean"), "a tree of unknown state")
    m = prov.get("machine", {})
    return (f"on {m.get('cpu', '?')} ({m.get('cpus', '?')} cpus), python {m.get('python', '?')}, "
            f"at a load average of {_num(prov.get('load_before'))} before and "
            f"{_num(prov.get('load_after'))} after; commit `{str(prov.get('commit', '?'))[:12]}` "
            f"({clean}), {prov.get('date', '?')}")


def _realism_record(data: dict[str, Any]) -> str:
    meta = data["meta"]
    return (f"{meta['runs']} runs of {meta['duration_s']:g} s on the {meta['engine']} engine in "
            f"{meta['wall_s']:.0f} s, {meta['jobs']} processes, "
            f"{provenance_line(data.get('provenance', {}))}.\n")


def _robots_record(data: dict[str, Any]) -> str:
    return (f"{data['duration_s']:g} s a run on the default engine, "
            f"{provenance_line(data.get('provenance', {}))}.\n")


def _engines_record(data: dict[str, Any]) -> str:
    parts = ", ".join(f"`{p['script']}` (best of {p['repeat']}, load {_num(p.get('load'))} "
                      f"at its end)" for p in data["parts"])
    return f"Measured by {parts}, {provenance_line(data.get('provenance', {}))}.\n"


def _cell(text: str) -> str:
    return text.replace("|", "\\|") or " "


def _engines_table(data: dict[str, Any], scripts: tuple[str, ...] = (
        "benchmarks/bench_engines.py", "benchmarks/bench_one_engine.py")) -> str:
    """Every row the engines' benchmarks (``scripts``) printed: the figure, its target, floor."""
    lines = ["| what | measured | target | floor | note |", "|---|---|---|---|---|"]
    for part in data["parts"]:
        if part["script"] not in scripts:
            continue
        for r in part["rows"]:
            lines.append("| " + " | ".join(_cell(r[k]) for k in ("what", "measured", "target",
                                                                 "floor", "note")) + " |")
    return "\n".join(lines) + "\n"


def _panda(data: dict[str, Any]) -> str:
    """The Panda by path, its sized drives against the paper's motor on every joint."""
    rows = {r["name"]: r for r in data["rows"]}
    sized, paper = rows["panda (sized)"], rows["panda (paper)"]

    def osc(r: dict[str, Any]) -> str:
        n = len(r["oscillating"])
        return "nothing oscillates" if not n else f"the check flags {n} coordinate(s)"

    return (f"Panda loaded by path from a 5-line minimal scenario: with its sized drives the "
            f"tracking error over the last second is {sized['tracking']:.2g} and {osc(sized)}; "
            f"with the paper's motor on every joint (`sizing = \"paper\"`) it is "
            f"{paper['tracking']:.2g}, {osc(paper)} and the drives reach "
            f"{paper['peak_V']:.0f} V.\n")


def _gym_result(data: dict[str, Any]) -> str:
    """docs/gym.md: the residual policy's return against the shipped controller's, the terms."""
    s, b, a = data["search"], data["before"], data["after"]

    def row(name: str, r: dict[str, Any]) -> str:
        t = r["terms"]
        return (f"| {name} | {r['return']:.4f} | {t['tracking']:.4f} | {t['force']:.4f} | "
                f"{t['effort']:.4f} | {r['final_tracking_error']:.3g} | "
                f"{r['final_force_error_N']:.3g} |")

    gain = a["return"] - b["return"]
    o = s["options"]
    return ("| controller | return | tracking | force | effort | ‖e_ζ‖ at the end [m, rad] | "
            "\\|e_λ\\| at the end [N] |\n|---|---|---|---|---|---|---|\n"
            + row("shipped robust controller (W = 0)", b) + "\n"
            + row("with the residual policy", a) + "\n\n"
            f"On {data['duration_s']:g} s episodes of the paper's task ({b['steps']} steps each), "
            f"CMA-ES ({o['generations']} generations of {o['popsize']}, σ₀ = {o['sigma0']:g}, "
            f"{o['n_params']} weights, {s['evaluations']} episodes) raised the return by "
            f"{gain:.4f} ({100 * gain / abs(b['return']):.1f} % of the shipped controller's "
            f"cost)." + _gym_evaluation(data.get("evaluation")) + "\n")


def _gym_evaluation(ev: dict[str, Any] | None) -> str:
    """The two controllers over the longer evaluation episode, or nothing."""
    if not ev:
        return ""
    b, a = ev["before"], ev["after"]
    return (f" Over {ev['duration_s']:g} s, past the search's horizon, the return is "
            f"{b['return']:.4f} without and {a['return']:.4f} with the residual, the largest "
            f"force error {b['max_force_error_N']:.3g} N and {a['max_force_error_N']:.3g} N, "
            f"‖e_ζ‖ at the end {b['final_tracking_error']:.3g} and "
            f"{a['final_tracking_error']:.3g}.")


def _gym_record(data: dict[str, Any]) -> str:
    return (f"The search took {data['search']['wall_s']:.0f} s ({data['env_steps']} environment "
            f"steps, the {data['engine']} engine), "
            f"{provenance_line(data.get('provenance', {}))}.\n")


def tables() -> dict[str, dict[str, Table]]:
    """Source -> block name -> its text from the stored data."""
    s = _module("realism_study")
    counts = [v for v in s.ENCODER_COUNTS if v]
    realism: dict[str, Table] = {"record": _realism_record}
    for factor, values in (("force_noise", s.FORCE_NOISE), ("encoder_counts", s.ENCODER_COUNTS),
                           ("encoder_counts_joint", s.ENCODER_COUNTS), ("delay", s.DELAYS),
                           ("recovery", list(s.RECOVERY))):
        realism[factor] = (lambda f, v: lambda d: s.table(d["results"], f, v) + "\n")(factor,
                                                                                     values)
    for factor in ("encoder_counts", "encoder_counts_joint"):
        realism[f"pose_{factor}"] = (lambda f: lambda d: s.pose_table(d["results"], f, counts)
                                     + "\n")(factor)
    b = _module("bench_any_robot")
    robots: dict[str, Table] = {"record": _robots_record, "panda": _panda,
                                "table": lambda d: b.table(d["rows"]) + "\n"}
    engines: dict[str, Table] = {
        "record": _engines_record, "table": _engines_table,
        "stepping": lambda d: _engines_table(d, ("benchmarks/bench_stepping.py",)),
        "gym": lambda d: _engines_table(d, ("benchmarks/bench_gym.py",))}
    e = _module("bench_erd")
    erd: dict[str, Table] = {
        "record": lambda d: f"Stored {provenance_line(d.get('provenance', {}))}.\n",
        "table": lambda d: e.table(d["rows"], d["duration_s"], e.header(d)) + "\n"}
    gym: dict[str, Table] = {"result": _gym_result, "record": _gym_record}
    return {"realism": realism, "robots": robots, "engines": engines, "erd": erd, "gym": gym}


def regenerate(text: str, data: dict[str, dict[str, Any]], where: str = "text") -> str:
    """The text with each block written anew from ``data`` (:func:`load`; through cogapp).

    Raises:
        KeyError: A block names no table of :func:`tables`, or a source without stored data.
    """
    from cogapp import Cog

    made = tables()
    for m in BLOCK.finditer(text):
        kind, name = m.group("kind"), m.group("name")
        if name not in made[kind]:
            raise KeyError(f"{where}: block {kind}({name!r}) names no table; the tables are "
                           f"{sorted(made[kind])}")
        if kind not in data:
            raise KeyError(f"{where}: block {kind}({name!r}): no stored {kind} data")

    def writer(kind: str) -> Callable[[str], None]:
        def write(name: str) -> None:
            import cog  # the module cogapp gives the block's code while it runs

            cog.out(made[kind][name](data[kind]))
        return write

    c = Cog()
    c.options.defines = {kind: writer(kind) for kind in made}
    return c.process_string(text, fname=where)


def main(argv: Sequence[str] | None = None) -> int:
    """Rewrites (or ``--check``s) the blocks of :data:`DOC_FILES`; returns the exit code."""
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--check", action="store_true", help="exit 1 if a block differs")
    args = ap.parse_args(argv)
    data = load()
    differ = []
    for path in DOC_FILES:
        old = path.read_text(encoding="utf-8")
        new = regenerate(old, data, str(path))
        if new == old:
            continue
        differ.append(path)
        if not args.check:
            from mobman_pin.io import atomic_write_text

            atomic_write_text(path, new)
            print(f"rewrote {path}")
    if args.check and differ:
        print(f"blocks differ from the stored data in {', '.join(map(str, differ))}; regenerate: "
              f".venv/bin/python tools/docs_tables.py", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

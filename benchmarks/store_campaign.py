"""Stores a finished campaign's table and report figures for the docs, with its run record.

After ``mobman campaign scenarios/campaigns/paper_robustness.toml --out DIR`` (its output saved
to LOG), this copies ``DIR/results.parquet``, ``DIR/campaign.json`` and ``DIR/campaign.toml`` to
``docs/data/paper_robustness/``, the report's figures ``DIR/figures/*.png`` to
``docs/figures/campaign_*.png``, and writes ``docs/data/paper_robustness/run.json``: the whole
call's wall time (the command's own "N runs in X s" line), the workers, the machine, the load
average before (``--load-before``) and after (``--load-after``, default now), the commit
(``--commit``, default HEAD) and the time it ended (a wrapper's ``end=<epoch>`` line in LOG,
else now). Then
``python tools/docs_statements.py`` writes docs/campaigns.md's numbers from them.

Run: ``.venv/bin/python benchmarks/store_campaign.py DIR LOG --load-before 2.1``.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import re
import shutil
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "docs" / "data" / "paper_robustness"
FIGURES = ROOT / "docs" / "figures"


def main() -> None:
    """Copies the table and figures and writes run.json (see the module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dir", type=Path, help="the campaign folder")
    ap.add_argument("log", type=Path, help="the saved output of mobman campaign")
    ap.add_argument("--load-before", type=float, required=True,
                    help="the load average when the campaign started")
    ap.add_argument("--load-after", type=float, default=None,
                    help="the load average when it ended (default: now)")
    ap.add_argument("--command", default="mobman campaign scenarios/campaigns/paper_robustness.toml"
                    " --out DIR", help="the command that ran it (for the record)")
    ap.add_argument("--commit", default=None,
                    help="the commit the campaign ran at (default: HEAD now)")
    args = ap.parse_args()
    log = args.log.read_text(encoding="utf-8", errors="replace")
    m = re.search(r"(\d+) runs in ([0-9.]+) s", log)
    w = re.search(r"to run on (\d+) workers?", log)
    if m is None or w is None:
        raise SystemExit(f"{args.log}: no 'N runs in X s' / 'on N workers' line: not a finished "
                         "campaign's output")
    end = re.search(r"end=([0-9.]+)", log)  # a wrapper's "end=<epoch>" line, if any
    ended = (datetime.datetime.fromtimestamp(float(end.group(1)), datetime.UTC) if end
             else datetime.datetime.now(datetime.UTC))
    DATA.mkdir(parents=True, exist_ok=True)
    for name in ("results.parquet", "campaign.json", "campaign.toml"):
        shutil.copy2(args.dir / name, DATA / name)
    for png in sorted((args.dir / "figures").glob("*.png")):
        shutil.copy2(png, FIGURES / f"campaign_{png.name}")
    commit = args.commit or subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT,
                                           capture_output=True, text=True,
                                           check=False).stdout.strip()
    model = ""
    try:
        cpuinfo = Path("/proc/cpuinfo").read_text(encoding="utf-8", errors="replace")
        found = re.search(r"^model name\s*:\s*(.+)$", cpuinfo, re.M)
        model = found.group(1).strip() if found else ""
    except OSError:
        pass
    record = {
        "runs": int(m.group(1)), "wall_time_s": float(m.group(2)), "workers": int(w.group(1)),
        "machine": model or f"{platform.machine()} {platform.processor() or ''}".strip(),
        "cpus": os.cpu_count(), "load_before": args.load_before,
        "load_after": args.load_after if args.load_after is not None else os.getloadavg()[0],
        "commit": commit, "date": ended.strftime("%Y-%m-%d %H:%M UTC"),
        "command": args.command,
    }
    (DATA / "run.json").write_text(json.dumps(record, indent=2) + "\n", encoding="utf-8")
    print(f"stored {DATA} and {FIGURES}/campaign_*.png: {record}")


if __name__ == "__main__":
    main()

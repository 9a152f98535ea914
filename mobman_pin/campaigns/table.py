"""A campaign's results table: one Parquet row per run.

Rows are written in part files as runs finish and merged into ``results.parquet``; they are read
back as a pandas DataFrame (:func:`load_results`).

Needs pyarrow and pandas (``pip install 'mobman-pin[campaigns]'``).
"""

from __future__ import annotations

import json
import math
import os
import time
import uuid
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from mobman_pin.campaigns.spec import Campaign, RunSpec
from mobman_pin.exceptions import CampaignError
from mobman_pin.extras import require
from mobman_pin.io import atomic_write
from mobman_pin.results.metrics import summary_columns

__all__ = ["CAMPAIGN_JSON", "CAMPAIGN_TOML", "CORRUPT_DIR", "LOCK_FILE", "PARTS_DIR",
           "RESULTS_FILE", "RUNS_DIR", "SUMMARY_COLUMNS", "clean_temporary", "consolidate",
           "current_runs", "load_results", "read_campaign_json", "read_table", "row", "schema",
           "table_files", "write_part", "write_table"]

RESULTS_FILE = "results.parquet"
PARTS_DIR = "parts"
CORRUPT_DIR = "corrupt"
"""Under ``parts/``: the results files that could not be read, moved there (never deleted)."""
RUNS_DIR = "runs"
CAMPAIGN_JSON = "campaign.json"
CAMPAIGN_TOML = "campaign.toml"
LOCK_FILE = ".campaign.lock"

#: Summary numbers copied into every row: column -> path in the run summary
#: (:func:`mobman_pin.results.metrics.summary_columns`, e.g. "max_after_1s.force_error_N").
SUMMARY_COLUMNS: Mapping[str, tuple[str, ...]] = summary_columns()


def schema(campaign: Campaign):
    """The Parquet schema of a campaign's rows (campaign.json in its metadata).

    Args:
        campaign: The campaign.

    Returns:
        A ``pyarrow.Schema``.
    """
    import pyarrow as pa

    fields = [
        pa.field("run_id", pa.string(), nullable=False),
        pa.field("sample", pa.int64(), nullable=False),
        pa.field("controller", pa.string(), nullable=False),
        pa.field("seed", pa.int64()),
        pa.field("engine", pa.string()),
        pa.field("status", pa.string()),
        pa.field("passed", pa.bool_()),
        pa.field("worst_bound", pa.string()),
        pa.field("margin", pa.float64()),
        pa.field("error", pa.string()),
        pa.field("wall_time_s", pa.float64()),
        pa.field("loop_time_s", pa.float64()),
        pa.field("sim_time_s", pa.float64()),
    ]
    for p in campaign.parameters:
        fields.append(pa.field(p.column, pa.int64() if p.kind.integer else pa.float64()))
    for b in campaign.bounds:
        fields.append(pa.field(f"bound.{b.name}", pa.float64()))
        fields.append(pa.field(f"pass.{b.name}", pa.bool_()))
    for col in SUMMARY_COLUMNS:
        fields.append(pa.field(col, pa.float64()))
    fields += [pa.field("saturated_steps", pa.int64()), pa.field("folder", pa.string()),
               pa.field("host", pa.string())]
    meta = {"mobman_campaign": json.dumps(campaign.to_dict())}
    return pa.schema(fields, metadata=meta)


def row(campaign: Campaign, spec: RunSpec, values: Mapping[str, float],
         result: Mapping[str, Any]) -> dict[str, Any]:
    """One row: the run's key, seed and parameter values, its result, and its verdict.

    Args:
        campaign: The campaign.
        spec: The run.
        values: The sample's parameter values.
        result: What :func:`~mobman_pin.campaigns.run.run_task` returned.

    Returns:
        Column -> value (``passed``, ``worst_bound`` and ``margin`` computed here).
    """
    row: dict[str, Any] = {"run_id": spec.run_id, "sample": spec.sample,
                           "controller": spec.controller, "seed": campaign.sample_seed(spec.sample)}
    for p in campaign.parameters:
        row[p.column] = int(values[p.path]) if p.kind.integer else float(values[p.path])
    row.update(result)
    ok = row.get("status") == "ok"
    verdicts = [row.get(f"pass.{b.name}") for b in campaign.bounds]
    row["passed"] = ok and all(v is not False for v in verdicts)
    worst, margin = None, math.nan
    for b in campaign.bounds:
        v = row.get(f"bound.{b.name}")
        if v is not None and not (v / b.limit <= margin):
            worst, margin = b.name, v / b.limit
    row["worst_bound"], row["margin"] = worst, (None if worst is None else margin)
    return row


def write_table(table, target: Path) -> None:
    """Writes a ``pyarrow.Table`` to a Parquet file atomically (:func:`mobman_pin.io.atomic_write`)."""
    import pyarrow.parquet as pq

    atomic_write(target, lambda f: pq.write_table(table, f))


def write_part(out: Path, rows: list[dict[str, Any]], schema) -> Path:
    """Writes rows to a new part file DIR/parts/part-<time>-<pid>-<random>.parquet.

    Args:
        out: The campaign folder.
        rows: The rows.
        schema: The campaign's :func:`schema`.

    Returns:
        The part file.
    """
    import pyarrow as pa

    name = f"part-{time.time_ns():020d}-{os.getpid()}-{uuid.uuid4().hex[:6]}.parquet"
    target = out / PARTS_DIR / name
    write_table(pa.Table.from_pylist(rows, schema=schema), target)
    return target


def table_files(out: Path) -> list[Path]:
    """The results files of a campaign folder: results.parquet, then the part files by age.

    Args:
        out: The campaign folder.

    Returns:
        The files (the part files in DIR/parts/corrupt/ are not among them).
    """
    files = [out / RESULTS_FILE] if (out / RESULTS_FILE).is_file() else []
    parts = out / PARTS_DIR
    if parts.is_dir():
        files += sorted(parts.glob("part-*.parquet"))  # names sort by write time
    return files


def _short(e: BaseException) -> str:
    text = " ".join(str(e).split())
    return f"{type(e).__name__}: {text[:200]}{'...' if len(text) > 200 else ''}"


def _set_aside(out: Path, f: Path) -> Path:
    """Moves an unreadable results file to DIR/parts/corrupt/ (a new name if one is there)."""
    folder = out / PARTS_DIR / CORRUPT_DIR
    folder.mkdir(parents=True, exist_ok=True)
    target = folder / f.name
    if target.exists():
        target = folder / f"{f.stem}-{time.time_ns():020d}{f.suffix}"
    os.replace(f, target)
    return target


def _read_file(f: Path):
    """One results file, with the key columns every row has."""
    import pyarrow.parquet as pq

    t = pq.read_table(f)
    missing = [c for c in ("run_id", "sample", "controller") if c not in t.column_names]
    if missing:
        raise ValueError(f"no column {', '.join(missing)}: not a campaign's results")
    return t


def read_table(out: Path, controllers: Sequence[str] | None = None, *,
               on_corrupt: str = "skip"):
    """All rows (newest per run id), sorted by sample and controller; and the files read.

    A file that cannot be read (truncated, not Parquet, not a campaign's results) is left out;
    its runs have no row, so ``--resume`` runs them again.

    Args:
        out: The campaign folder.
        controllers: The order of the controllers (default: by name).
        on_corrupt: What else to do with an unreadable file: "skip" (nothing), "warn" (a
            :class:`~mobman_pin.exceptions.CorruptResultsWarning` naming it) or "set_aside"
            (move it to DIR/parts/corrupt/ and warn; only with the folder's lock held).

    Returns:
        (the table, or None without rows; the files read).
    """
    import pyarrow as pa

    tables, files = [], []
    for f in table_files(out):
        try:
            tables.append(_read_file(f))
            files.append(f)
        except Exception as e:  # noqa: BLE001 - pyarrow raises ArrowInvalid, OSError, ...
            if on_corrupt == "set_aside":
                moved = _set_aside(out, f)
                _warn(f"{f}: cannot be read ({_short(e)}); moved to {moved} (kept, not "
                      f"deleted); its runs are run again")
            elif on_corrupt == "warn":
                _warn(f"{f}: cannot be read ({_short(e)}); its rows are left out (`mobman "
                      f"campaign ... --resume` moves it to {PARTS_DIR}/{CORRUPT_DIR}/ and runs "
                      f"its runs again)")
    if not tables:
        return None, files
    table = pa.concat_tables(tables, promote_options="default")
    ids = table.column("run_id").to_pylist()
    last = {rid: i for i, rid in enumerate(ids)}
    samples = table.column("sample").to_pylist()
    ctl = table.column("controller").to_pylist()
    order = {c: k for k, c in enumerate(controllers or sorted(set(ctl)))}
    idx = sorted(last.values(), key=lambda i: (samples[i], order.get(ctl[i], len(order)), ctl[i]))
    table = table.take(pa.array(idx, pa.int64()))
    if tables[0].schema.metadata:
        table = table.replace_schema_metadata(tables[-1].schema.metadata)
    return table, files


def _warn(message: str) -> None:
    import warnings

    from mobman_pin.exceptions import CorruptResultsWarning

    warnings.warn(message, CorruptResultsWarning, stacklevel=3)


def current_runs(table, campaign: Campaign) -> set[str]:
    """The run ids of ``table`` that are runs of ``campaign`` as it is defined now.

    A folder resumed with fewer controllers or samples keeps the other rows, which are not its
    runs.

    Args:
        table: A results table (pyarrow), or None.
        campaign: The campaign.

    Returns:
        The run ids.
    """
    from mobman_pin.campaigns.model import run_id

    if table is None:
        return set()
    ctl = set(campaign.controllers)
    n = campaign.n_samples
    out = set()
    for rid, s, c in zip(table.column("run_id").to_pylist(), table.column("sample").to_pylist(),
                         table.column("controller").to_pylist(), strict=True):
        if c in ctl and s is not None and 0 <= s < n and rid == run_id(s, c):
            out.add(rid)
    return out


def clean_temporary(out: Path) -> list[Path]:
    """Removes what a killed campaign left half-written in its folder.

    Call it with the folder's lock held. It removes the hidden temporary files of its atomic
    writes (``.NAME.*.tmp`` in the folder and in ``parts/``, ``.NAME.*.png`` in ``figures/``)
    and the temporary run folders (``runs/.ID.tmp-*``); a previous run folder moved aside
    (``runs/.ID.old-*``) is moved back when its run folder is missing, else removed.

    Args:
        out: The campaign folder.

    Returns:
        What was removed (or moved back).
    """
    import shutil

    done: list[Path] = []
    for folder, pattern in ((out, ".*.tmp"), (out / PARTS_DIR, ".*.tmp"),
                            (out / "figures", ".*.png")):
        if folder.is_dir():
            for f in folder.glob(pattern):
                if f.is_file() and not f.is_symlink():
                    f.unlink(missing_ok=True)
                    done.append(f)
    runs = out / RUNS_DIR
    if runs.is_dir():
        for d in sorted(runs.glob(".*")):
            if not d.is_dir() or d.is_symlink():
                continue
            head, tmp, _ = d.name[1:].rpartition(".tmp-")
            if tmp:
                shutil.rmtree(d, ignore_errors=True)
                done.append(d)
                continue
            head, old, _ = d.name[1:].rpartition(".old-")
            if old and head:
                if (runs / head).exists():
                    shutil.rmtree(d, ignore_errors=True)
                else:
                    os.replace(d, runs / head)
                done.append(d)
    return done


def consolidate(out: Path, controllers: Sequence[str] | None = None) -> int:
    """Merges the part files into results.parquet (atomically; with the folder's lock held).

    A file that cannot be read is moved to DIR/parts/corrupt/ first (never overwritten or
    deleted).

    Args:
        out: The campaign folder.
        controllers: The order of the controllers.

    Returns:
        The number of rows.
    """
    table, files = read_table(out, controllers, on_corrupt="set_aside")
    if table is None:
        return 0
    parts = [f for f in files if f.parent.name == PARTS_DIR]
    if parts or not (out / RESULTS_FILE).is_file():
        write_table(table, out / RESULTS_FILE)
        for f in parts:  # only once their rows are in results.parquet
            f.unlink(missing_ok=True)
    return table.num_rows


def load_results(out_dir: str | os.PathLike):
    """The results table of a campaign folder as a pandas DataFrame, one row per run.

    Reads the consolidated ``results.parquet`` and any part files a killed or running campaign
    left (the newest row of a run id wins), sorted by sample and controller. ``df.attrs
    ["campaign"]`` holds DIR/campaign.json when present. A file that cannot be read (a
    truncated part file) is left out with a
    :class:`~mobman_pin.exceptions.CorruptResultsWarning` naming it; ``--resume`` sets it aside
    and runs its runs again.

    The table holds every row the folder has, also those of runs that are no longer in the
    campaign (a folder resumed with fewer controllers or samples); ``df.attrs["campaign"]
    ["controllers"]`` and ``["n_samples"]`` say which runs the campaign has now.

    Args:
        out_dir: The campaign folder.

    Returns:
        The table (pandas DataFrame).

    Raises:
        CampaignError: If the folder holds no results.
        MissingExtraError: If pyarrow or pandas (the ``campaigns`` extra) is not installed.
    """
    require("campaigns", "pyarrow", "pandas", what="mobman_pin.campaigns.load")
    import pandas as pd
    import pyarrow as pa

    out = Path(out_dir)
    meta = read_campaign_json(out)
    table, _ = read_table(out, (meta or {}).get("controllers"), on_corrupt="warn")
    if table is None:
        raise CampaignError(str(out), f"no campaign results here ({RESULTS_FILE} or "
                                      f"{PARTS_DIR}/part-*.parquet)")
    mapping = {pa.bool_(): pd.BooleanDtype(), pa.int64(): pd.Int64Dtype()}
    df = table.to_pandas(types_mapper=mapping.get)
    if meta is not None:
        df.attrs["campaign"] = meta
    return df


def read_campaign_json(out: Path) -> dict[str, Any] | None:
    """DIR/campaign.json, or None when there is none.

    Args:
        out: The campaign folder.

    Returns:
        The parsed campaign.json.

    Raises:
        CampaignError: If it is not JSON.
    """
    p = out / CAMPAIGN_JSON
    if not p.is_file():
        return None
    try:
        return json.loads(p.read_text(encoding="utf-8"))
    except ValueError as e:
        raise CampaignError(str(p), f"cannot read: {e}") from e

"""The report of a campaign folder: summary.md and figures/*.png (matplotlib, Agg).

* ``figures/pass_rate.png``: per controller, the share of runs that passed every bound, failed
  a bound, diverged or raised, with the pass rate's 95 % (Wilson) interval;
* ``figures/errors.png``: the distribution of each bound's statistic per controller, with its
  limit;
* ``figures/pass_rate_vs_parameters.png``: the pass rate against each varied parameter (binned,
  or per grid value): where each controller breaks;
* ``figures/margin_vs_parameters.png``: each run's worst bound ratio (statistic / limit; < 1
  passes) against each varied parameter.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mobman_pin.extras import require
from mobman_pin.io import atomic_write, atomic_write_text

__all__ = ["bins_for", "current_rows", "wilson_interval", "write_report"]

FIGURES = ("pass_rate.png", "errors.png", "pass_rate_vs_parameters.png",
           "margin_vs_parameters.png")


def wilson_interval(passed: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """The Wilson score interval of a pass rate (95 % by default).

    Args:
        passed: Runs that passed.
        n: Runs.
        z: Normal quantile of the confidence level.

    Returns:
        (low, high) in [0, 1]; (0, 1) for n = 0.
    """
    if n <= 0:
        return 0.0, 1.0
    p = passed / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    # it holds p (round-off of c + h at p = 1 is below 1, e.g. n = 4)
    return max(0.0, min(p, c - h)), min(1.0, max(p, c + h))


def bins_for(values: np.ndarray, grid: bool, n_target: int | None = None
             ) -> tuple[np.ndarray, list[str]]:
    """Bins for a parameter's values: one per grid value, else equal-width bins.

    Args:
        values: The parameter's values over the runs.
        grid: True for a grid parameter.
        n_target: Number of bins (default: about the square root of the distinct values,
            2 to 8).

    Returns:
        (bin index per value, a label per bin).
    """
    v = np.asarray(values, float)
    uniq = np.unique(v[np.isfinite(v)])
    if grid or uniq.size <= 1:
        labels = [f"{u:.4g}" for u in uniq]
        return np.searchsorted(uniq, v), labels
    n = n_target or int(min(8, max(2, round(math.sqrt(uniq.size)))))
    edges = np.linspace(uniq[0], uniq[-1], n + 1)
    idx = np.clip(np.searchsorted(edges, v, side="right") - 1, 0, n - 1)
    labels = [f"[{edges[k]:.3g}, {edges[k + 1]:.3g}{']' if k == n - 1 else ')'}"
              for k in range(n)]
    return idx, labels


def fit_title(fig: Any, text: str, *, fontsize: float = 10, ax: Any = None) -> Any:
    """Sets a figure's suptitle (or ``ax``'s title) wrapped to the figure's width.

    A title longer than the figure is wide was cut off at its edges (a campaign with one or
    two parameters has a narrow figure): the text is wrapped at word boundaries so that each
    line fits, measured with the figure's renderer.

    Args:
        fig: The matplotlib figure.
        text: The title; existing line breaks are kept.
        fontsize: Its size [pt].
        ax: An axes to title instead of the figure.

    Returns:
        The title's Text artist.
    """
    import textwrap

    frac = ax.get_position().width if ax is not None else 0.96
    width_px = fig.get_figwidth() * fig.dpi * frac
    renderer = fig.canvas.get_renderer()
    probe = fig.text(0, 0, "x" * 40, fontsize=fontsize)
    char_px = probe.get_window_extent(renderer).width / 40
    probe.remove()
    n = max(16, int(width_px / max(char_px, 1e-9)))
    wrapped = "\n".join(textwrap.fill(line, n) if line else line for line in text.split("\n"))
    if ax is not None:
        return ax.set_title(wrapped, fontsize=fontsize)
    return fig.suptitle(wrapped, fontsize=fontsize)


def _save(fig: Any, path: Path) -> Path:
    """Writes the figure as a PNG (atomically) and closes it."""
    import matplotlib.pyplot as plt

    try:
        return atomic_write(path, lambda f: fig.savefig(f, dpi=110, format="png"))
    finally:
        plt.close(fig)


def _outcome(df: Any) -> np.ndarray:
    """"passed", "failed" (a bound), "diverged" or "raised" per row."""
    status = df["status"].astype(str).to_numpy()
    passed = df["passed"].fillna(False).astype(bool).to_numpy()
    out = np.where(passed, "passed", "failed").astype(object)
    out[status == "diverged"] = "diverged"
    out[status == "error"] = "raised"
    return out


def _controllers(df: Any, meta: dict) -> list[str]:
    seen = list(dict.fromkeys(df["controller"].astype(str)))
    order = [c for c in meta.get("controllers", []) if c in seen]
    return order + [c for c in seen if c not in order]


def _params(df: Any, meta: dict) -> list[dict]:
    params = [p for p in meta.get("parameters", []) if p.get("column") in df.columns]
    if not params:
        params = [{"path": c[len("param."):], "column": c, "kind": "uniform", "unit": ""}
                  for c in df.columns if c.startswith("param.")]
    return params


def _bounds(df: Any, meta: dict) -> list[dict]:
    bounds = [b for b in meta.get("bounds", []) if f"pass.{b['name']}" in df.columns]
    if not bounds:
        bounds = [{"name": c[len("pass."):], "text": c[len("pass."):], "limit": math.nan,
                   "unit": ""} for c in df.columns if c.startswith("pass.")]
    return bounds


# ====================================================================== figures


def _fig_pass_rate(df: Any, meta: dict, path: Path) -> Path:
    import matplotlib.pyplot as plt

    ctl = _controllers(df, meta)
    oc = _outcome(df)
    kinds = [("passed", "#2a9d8f"), ("failed", "#e9c46a"), ("diverged", "#f4a261"),
             ("raised", "#e76f51")]
    fig, ax = plt.subplots(figsize=(max(4.5, 1.4 * len(ctl) + 2), 3.8), layout="constrained")
    x = np.arange(len(ctl))
    bottom = np.zeros(len(ctl))
    cvals = df["controller"].astype(str).to_numpy()
    n = np.array([(cvals == c).sum() for c in ctl])
    for kind, color in kinds:
        frac = np.array([((cvals == c) & (oc == kind)).sum() for c in ctl]) / np.maximum(n, 1)
        ax.bar(x, frac, bottom=bottom, color=color, label=kind, width=0.6)
        bottom += frac
    for i, c in enumerate(ctl):
        k = int(((cvals == c) & (oc == "passed")).sum())
        lo, hi = wilson_interval(k, int(n[i]))
        rate = k / max(n[i], 1)
        # all passed or none: the interval ends at the rate, up to round-off of either sign
        ax.errorbar(i, rate, yerr=[[max(0.0, rate - lo)], [max(0.0, hi - rate)]],
                    color="black", capsize=4, lw=1)
        ax.text(i, 1.02, f"{k}/{n[i]}", ha="center", va="bottom", fontsize=9)
    ax.set_xticks(x, ctl)
    ax.set_ylim(0, 1.12)
    ax.set_ylabel("share of runs")
    fit_title(fig, f"campaign {meta.get('name', '')}: outcome per controller\n"
              "(error bars: the pass rate's 95 % Wilson interval)", ax=ax)
    ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=8)
    return _save(fig, path)


def _fig_errors(df: Any, meta: dict, path: Path) -> Path:
    ctl = _controllers(df, meta)
    bounds = [b for b in _bounds(df, meta)
              if f"bound.{b['name']}" in df.columns and df[f"bound.{b['name']}"].notna().any()]
    fig, axes = _axes_grid(len(bounds), (4.2, 3.3))
    rng = np.random.default_rng(0)  # jitter only
    cvals = df["controller"].astype(str).to_numpy()
    for ax, b in zip(axes.flat, bounds, strict=False):
        v = df[f"bound.{b['name']}"].to_numpy(dtype=float, na_value=np.nan)
        limit = float(b.get("limit", math.nan))
        pos = v[np.isfinite(v) & (v > 0)]
        floor = min(pos.min() if pos.size else limit, limit) / 10 if math.isfinite(limit) else (
            pos.min() / 10 if pos.size else 1e-12)
        for i, c in enumerate(ctl):
            y = v[(cvals == c) & np.isfinite(v)]
            if y.size == 0:
                continue
            y = np.maximum(y, floor)
            ax.boxplot([y], positions=[i], widths=0.5, showfliers=False)
            ax.plot(i + rng.uniform(-0.18, 0.18, y.size), y, ".", alpha=0.6, ms=4)
        if math.isfinite(limit):
            ax.axhline(limit, color="red", lw=1, ls="--", label=f"limit {limit:g}")
            ax.legend(fontsize=7, loc="best")
        ax.set_yscale("log")
        ax.set_xticks(range(len(ctl)), ctl, fontsize=8)
        fit_title(fig, f"{b['name']}: {b.get('text', '')}", fontsize=8, ax=ax)
        unit = b.get("unit", "")
        ax.set_ylabel({"-": "fraction (of the set-point)", "m|rad": "m, rad"}.get(unit, unit),
                      fontsize=8)
    if not bounds:
        axes.flat[0].text(0.5, 0.5, "no bound was evaluated", ha="center", va="center")
    fit_title(fig, "bound statistics per controller (points at the bottom edge: below the axis)")
    return _save(fig, path)


def _axes_grid(n: int, size: tuple[float, float] = (4.4, 3.2)):
    """A figure of n panels [inches each], 3 a row; the unused ones switched off."""
    import matplotlib.pyplot as plt

    cols = min(3, max(1, n))
    rows = math.ceil(max(1, n) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(size[0] * cols, size[1] * rows), squeeze=False,
                             layout="constrained")
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    return fig, axes


def _fig_pass_vs_params(df: Any, meta: dict, path: Path) -> Path:
    params = _params(df, meta)
    ctl = _controllers(df, meta)
    fig, axes = _axes_grid(len(params))
    passed = _outcome(df) == "passed"
    cvals = df["controller"].astype(str).to_numpy()
    for ax, p in zip(axes.flat, params, strict=False):
        v = df[p["column"]].to_numpy(dtype=float, na_value=np.nan)
        idx, labels = bins_for(v, p.get("kind") == "grid")
        centers = np.array([np.nanmean(v[idx == k]) if (idx == k).any() else np.nan
                            for k in range(len(labels))])
        for i, c in enumerate(ctl):
            m = cvals == c
            rate = np.array([passed[m & (idx == k)].mean() if (m & (idx == k)).any()
                             else np.nan for k in range(len(labels))])
            # markers and dashes differ, so that controllers at the same rate stay visible
            ax.plot(centers, rate, marker="os^Dv"[i % 5], ls=("-", "--", ":", "-.")[i % 4],
                    label=c, ms=6 - (i % 3), color=f"C{i % 10}")
        ax.set_ylim(-0.05, 1.05)
        ax.set_xlabel(f"{p['path']} [{p.get('unit', '')}]", fontsize=8)
        ax.set_ylabel("pass rate", fontsize=8)
        ax.grid(alpha=0.3)
    if params:
        fig.legend(*axes.flat[0].get_legend_handles_labels(), loc="outside lower center",
                   ncols=min(len(ctl), 6), fontsize=8)
    else:
        axes.flat[0].text(0.5, 0.5, "no parameter is varied", ha="center", va="center")
    fit_title(fig, "pass rate against each varied parameter (binned; points at the bins' mean)")
    return _save(fig, path)


def _fig_margin_vs_params(df: Any, meta: dict, path: Path) -> Path:
    params = _params(df, meta)
    ctl = _controllers(df, meta)
    fig, axes = _axes_grid(len(params))
    margin = df["margin"].to_numpy(dtype=float, na_value=np.nan)
    oc = _outcome(df)
    fin = margin[np.isfinite(margin) & (margin > 0)]
    top = max(10.0, fin.max() * 2) if fin.size else 10.0
    bottom = min(0.1, fin.min() / 2) if fin.size else 0.1
    cvals = df["controller"].astype(str).to_numpy()
    worst = (df["worst_bound"].astype(object).to_numpy() if "worst_bound" in df.columns
             else np.full(len(df), None, dtype=object))
    names = [b["name"] for b in _bounds(df, meta)]
    names += sorted({str(w) for w in worst if w is not None and str(w) not in names
                     and w == w})
    shapes = dict(zip(names, "os^Dv<>ph*", strict=False))
    colors = {c: f"C{i % 10}" for i, c in enumerate(ctl)}
    for ax, p in zip(axes.flat, params, strict=False):
        v = df[p["column"]].to_numpy(dtype=float, na_value=np.nan)
        for c in ctl:
            m = cvals == c
            for b, shape in shapes.items():
                ok = m & np.isfinite(margin) & (worst == b)
                if ok.any():
                    ax.plot(v[ok], np.maximum(margin[ok], bottom), shape, color=colors[c],
                            ms=3.5, alpha=0.65, ls="none")
            bad = m & np.isin(oc, ["diverged", "raised"])
            if bad.any():
                ax.plot(v[bad], np.full(bad.sum(), top), "x", color=colors[c], ls="none")
        ax.axhline(1.0, color="red", lw=1, ls="--")
        ax.set_yscale("log")
        ax.set_ylim(bottom / 1.5, top * 1.5)
        ax.set_xlabel(f"{p['path']} [{p.get('unit', '')}]", fontsize=8)
        ax.set_ylabel("worst statistic / limit", fontsize=8)
        ax.grid(alpha=0.3)
    if params:
        from matplotlib.lines import Line2D

        handles = [Line2D([], [], color=colors[c], marker="o", ls="none", label=c) for c in ctl]
        handles += [Line2D([], [], color="0.3", marker=shape, ls="none",
                           label=f"worst: {b}") for b, shape in shapes.items()
                    if (worst == b).any()]
        if np.isin(oc, ["diverged", "raised"]).any():
            handles.append(Line2D([], [], color="0.3", marker="x", ls="none",
                                  label="diverged or raised"))
        fig.legend(handles=handles, loc="outside lower center", ncols=min(len(handles), 6),
                   fontsize=8)
    else:
        axes.flat[0].text(0.5, 0.5, "no parameter is varied", ha="center", va="center")
    fit_title(fig, "worst bound ratio per run (< 1 passes; the marker is the worst bound; x at "
                   "the top: diverged or raised)")
    return _save(fig, path)


# ====================================================================== summary.md


def _fmt(x: Any, spec: str = ".3g") -> str:
    try:
        xf = float(x)
    except (TypeError, ValueError):
        return "n/a"
    return "n/a" if not math.isfinite(xf) else format(xf, spec)


def _is_false(x: Any) -> bool:
    try:
        return x is not None and not bool(x != x) and not bool(x)  # NA and NaN are not False
    except TypeError:  # pd.NA
        return False


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join(["---"] * len(header)) + "|"]
    out += ["| " + " | ".join(c.replace("|", "\\|") for c in r) + " |" for r in rows]
    return out


def _summary(df: Any, meta: dict, figures: Sequence[Path], out: Path, others: int = 0) -> str:
    ctl = _controllers(df, meta)
    params = _params(df, meta)
    bounds = _bounds(df, meta)
    oc = _outcome(df)
    cvals = df["controller"].astype(str).to_numpy()
    n_runs = int(meta.get("n_runs", len(df)))
    L: list[str] = [f"# Campaign `{meta.get('name', out.name)}`", ""]
    if meta.get("description"):
        L += [meta["description"], ""]
    run = meta.get("run", {})
    engines = ", ".join(sorted(set(df["engine"].dropna().astype(str)))) or "n/a"
    wall = df["wall_time_s"].to_numpy(dtype=float, na_value=np.nan)
    sim = df["sim_time_s"].to_numpy(dtype=float, na_value=np.nan)
    L += [
        f"* base scenario: `{meta.get('scenario', '?')}` ({meta.get('scenario_path', '')})",
        f"* controllers: {', '.join(ctl)}",
        f"* samples: {meta.get('n_samples', '?')} ({meta.get('samples', '?')} random draws x "
        f"{meta.get('grid_size', '?')} grid points), seed {meta.get('seed', '?')}",
        f"* runs in the table: {len(df)} of {n_runs}"
        + ("" if len(df) >= n_runs else " (**incomplete**: `--resume` runs the rest)")
        + (f"; {others} more row{'s' if others != 1 else ''} of runs this campaign no longer "
           f"has (other controllers or samples) are in results.parquet, not in this report"
           if others else ""),
        f"* simulated time per run: {_fmt(run.get('duration'))} s"
        if run.get("duration") else "* simulated time per run: the scenario's",
        f"* engine: {engines}",
        f"* wall time per run: mean {_fmt(np.nanmean(wall) if wall.size else math.nan)} s, "
        f"max {_fmt(np.nanmax(wall) if np.isfinite(wall).any() else math.nan)} s; "
        f"sum {_fmt(np.nansum(wall))} s of worker time"
        + (f" ({_fmt(np.nansum(sim) / np.nansum(wall))} s simulated per wall second)"
           if np.nansum(wall) > 0 else ""),
        "",
    ]
    # bounds
    L += ["## Acceptance bounds", ""]
    rows = []
    for b in bounds:
        col = df.get(f"pass.{b['name']}")
        evaluated = int(col.notna().sum()) if col is not None else 0
        rows.append([b["name"], b.get("text", ""), b.get("reason") or "set by the campaign file",
                     f"{evaluated} of {len(df)}"])
    L += _table(["bound", "the run passes if", "why (docs/acceptance.md)",
                 "runs where it was evaluated"], rows)
    if any(int(df[f"pass.{b['name']}"].notna().sum()) == 0 for b in bounds):
        L += ["", "A bound evaluated in no run has a window (t >= after) past the simulated "
                  "time, or a metric the controllers do not define; it does not count."]
    L += ["", "A run passes when it ran to the end (did not diverge or raise) and every "
              "evaluated bound holds.", ""]
    # pass rate
    L += ["## Pass rate per controller", ""]
    rows = []
    for c in ctl:
        m = cvals == c
        n = int(m.sum())
        k = int((m & (oc == "passed")).sum())
        lo, hi = wilson_interval(k, n)
        per = []
        for b in bounds:
            col = df[f"pass.{b['name']}"][m]
            ev = col.dropna()
            if len(ev):
                per.append(f"{b['name']} {int(ev.astype(bool).sum())}/{len(ev)}")
        rows.append([c, str(n), str(k), f"{100 * k / max(n, 1):.0f} % "
                     f"({100 * lo:.0f}-{100 * hi:.0f} %)",
                     str(int((m & (oc == "failed")).sum())),
                     str(int((m & (oc == "diverged")).sum())),
                     str(int((m & (oc == "raised")).sum())), ", ".join(per) or "n/a"])
    L += _table(["controller", "runs", "passed", "pass rate (95 % interval)", "failed a bound",
                 "diverged", "raised", "passed per bound"], rows)
    L += ["", "![pass rate](figures/pass_rate.png)", ""]
    # distributions
    L += ["## Bound statistics", ""]
    rows = []
    for b in bounds:
        col = f"bound.{b['name']}"
        for c in ctl:
            v = df[col][cvals == c].to_numpy(dtype=float, na_value=np.nan)
            v = v[np.isfinite(v)]
            if v.size == 0:
                continue
            rows.append([b["name"], c, _fmt(np.median(v)), _fmt(np.quantile(v, 0.9)),
                         _fmt(v.max()), _fmt(b.get("limit")) + f" {b.get('unit', '')}"])
    L += _table(["bound", "controller", "median", "90 %", "max", "limit"], rows) if rows else [
        "No bound was evaluated."]
    L += ["", "![bound statistics](figures/errors.png)", ""]
    # where it breaks
    L += ["## Where it breaks", ""]
    if not params:
        L += ["No parameter is varied.", ""]
    passed = oc == "passed"
    for p in params:
        v = df[p["column"]].to_numpy(dtype=float, na_value=np.nan)
        idx, labels = bins_for(v, p.get("kind") == "grid")
        L += [f"### `{p['path']}` [{p.get('unit', '')}] ({p.get('kind', '')})", ""]
        rows = []
        for k, lab in enumerate(labels):
            r = [lab]
            for c in ctl:
                m = (cvals == c) & (idx == k)
                r.append(f"{100 * passed[m].mean():.0f} % ({int(m.sum())})" if m.any() else "-")
            rows.append(r)
        L += _table([p["path"]] + [f"{c} pass rate (runs)" for c in ctl], rows)
        L += [""]
    L += ["![pass rate against parameters](figures/pass_rate_vs_parameters.png)", "",
          "![worst bound ratio against parameters](figures/margin_vs_parameters.png)", ""]
    # failures
    bad = np.flatnonzero(oc != "passed")
    L += ["## Runs that did not pass", ""]
    if bad.size == 0:
        L += ["None.", ""]
    else:
        rows = []
        for i in bad[:30]:
            r = df.iloc[int(i)]
            if oc[i] == "failed":
                failed = [b for b in bounds if _is_false(r[f"pass.{b['name']}"])]
                why = ", ".join(f"{b['name']} {_fmt(r['bound.' + b['name']])} >= "
                                f"{_fmt(b.get('limit'))}" for b in failed)
            else:
                why = str(r["error"])[:160].replace("|", "/")
            folder = r.get("folder")
            rows.append([str(r["run_id"]), oc[i], why,
                         f"`{folder}`" if isinstance(folder, str) and folder else "-"])
        L += _table(["run", "outcome", "why", "run folder"], rows)
        if bad.size > 30:
            L += ["", f"... and {bad.size - 30} more (see results.parquet)."]
        L += [""]
    L += ["Read the table with `mobman_pin.campaigns.load(DIR)` (a pandas DataFrame).", ""]
    return "\n".join(L)


def write_report(out_dir: str | os.PathLike, log: Callable[..., None] | None = print) -> Path:
    """Writes DIR/summary.md and DIR/figures/*.png from the campaign's results.

    Args:
        out_dir: The campaign folder.
        log: Where the message naming the files goes (None: nowhere).

    Returns:
        The path of summary.md.

    Raises:
        CampaignError: If the folder holds no results.
        MissingExtraError: If pyarrow or pandas (the ``campaigns`` extra) or matplotlib (the
            ``figures`` extra) is not installed.
    """
    require(("campaigns", "figures"), "pyarrow", "pandas", "matplotlib",
            what="mobman_pin.campaigns.write_report")
    import matplotlib

    matplotlib.use("Agg")
    from mobman_pin.campaigns.table import load_results

    out = Path(out_dir)
    df = load_results(out)
    meta = dict(df.attrs.get("campaign") or {})
    df, others = current_rows(df, meta)
    fig_dir = out / "figures"
    path = out / "summary.md"
    makers = [_fig_pass_rate, _fig_errors, _fig_pass_vs_params, _fig_margin_vs_params]
    figs = [fig_dir / name for name in FIGURES]
    # summary.md first: a figure that cannot be drawn does not cost the summary
    atomic_write_text(path, _summary(df, meta, figs, out, others))
    failed = []
    for make, fig in zip(makers, figs, strict=True):
        try:
            make(df, meta, fig)
        except Exception as e:  # noqa: BLE001 - one figure, said in a warning
            import matplotlib.pyplot as plt

            plt.close("all")
            failed.append(f"{fig.name} ({type(e).__name__}: {e})")
    if failed:
        from mobman_pin.exceptions import warn

        warn(f"report of {out}: could not draw {', '.join(failed)}; summary.md is written")
    if log:
        log(f"report: {path} and {len(figs) - len(failed)} figures in {fig_dir}")
    return path


def current_rows(df: Any, meta: dict) -> tuple[Any, int]:
    """The rows of the runs the campaign has now, and how many other rows the table holds.

    The campaign's runs are its campaign.json's controllers and samples; a folder resumed with
    fewer controllers or samples keeps the rows of the runs it no longer has.

    Args:
        df: The results table (pandas).
        meta: campaign.json.

    Returns:
        (the rows of the campaign's runs, the number of other rows).
    """
    ctl = meta.get("controllers")
    n = meta.get("n_samples")
    if not ctl or not isinstance(n, int) or df.empty:
        return df, 0
    keep = (df["controller"].astype(str).isin([str(c) for c in ctl])
            & (df["sample"].astype("Int64") < n).fillna(False).astype(bool))
    return df[keep.to_numpy()].reset_index(drop=True), int((~keep).sum())

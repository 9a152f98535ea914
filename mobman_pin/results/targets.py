"""A run's key numbers beside the targets it is judged by.

The targets are a scenario's ``[targets]`` (:mod:`mobman_pin.results.bounds`), by default the
acceptance bounds (:data:`mobman_pin.results.bounds.ACCEPTANCE_BOUNDS`, the ones campaigns use by
default; each has its reason, docs/acceptance.md): the contact force within 1 % of λ_d after
1 s, the tracking error ‖ζ − ζ_d‖ below 0.02 after 5 s, the drives' current tracking error
|I − I_ref(t−)| below 0.01 A after 1 s, and the contact and rolling residuals |h(q)|, ‖A(q) q̇‖
below 1e-6. Each is evaluated on the logged samples exactly as a campaign evaluates it
(:func:`mobman_pin.results.bounds.evaluate_bounds`). ``mobman simulate`` prints them at the end
of a run (and summary.json keeps them) and ``mobman reproduce`` puts them in ``summary.md``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

__all__ = ["Target", "default_targets", "evaluate_targets", "format_targets", "target_phrase"]

#: What each default bound measures, in words (metric name -> phrase).
_PHRASES: Mapping[str, str] = {
    "force_error": "|λ_h − λ_d|",
    "tracking_error": "‖ζ − ζ_d‖",
    "force_error_rel": "|λ_h − λ_d| / |λ_d|",
    "current_error": "|I − I_ref(t−)|",
    "current_lag": "|I_ref(t) − I_ref(t−)|",
    "residual_h": "|h(q)|",
    "residual_Av": "‖A(q) q̇‖",
    "residual_Jv": "|J(q) q̇|",
    "voltage": "|v|",
    "current": "|I|",
}
_ASCII = (("q̇", "qdot"), ("λ", "lambda"), ("ζ", "zeta"), ("‖", "|"), ("−", "-"), ("≥", ">="))


def _ascii(text: str) -> str:
    for a, b in _ASCII:
        text = text.replace(a, b)
    return text


def default_targets() -> tuple[Any, ...]:
    """The default targets: :data:`mobman_pin.results.bounds.ACCEPTANCE_BOUNDS` (Bound objects)."""
    from mobman_pin.results.bounds import ACCEPTANCE_BOUNDS

    return ACCEPTANCE_BOUNDS


@dataclass(frozen=True)
class Target:
    """One target and the run's value for it.

    Attributes:
        name: The bound's name ("force", "tracking", ...).
        what: What is measured, e.g. "max |λ_h − λ_d| over t ≥ 1 s".
        unit: The unit of value and limit ("N", "A", "m", "m/s", "m|rad", "-" for a fraction).
        limit: The bound: the run meets the target if value < limit.
        value: The run's statistic, or None when it is not defined (the run is shorter than
            the window, or the controller has no current reference).
        met: value < limit, or None with value.
        after: Start of the window [s].
    """

    name: str
    what: str
    unit: str
    limit: float
    value: float | None
    met: bool | None
    after: float


def target_phrase(bound: Any) -> str:
    """What a bound measures, e.g. "max |λ_h − λ_d| over t ≥ 1 s" (the window only if > 0)."""
    phrase = _PHRASES.get(bound.metric, bound.metric)
    window = f" over t ≥ {bound.after:g} s" if bound.after > 0 else ""
    return f"{bound.stat} {phrase}{window}"


def evaluate_targets(run: Any, bounds: Sequence[Any] | None = None) -> list[Target]:
    """The run's value for each target.

    Args:
        run: A :class:`~mobman_pin.sim.loop.SimulationResult`, a
            :class:`~mobman_pin.results.rundir.RunResult`, or anything indexable by signal name
            (``t``, ``lambda_h``, ``lambda_d``, ``zeta``, ``zeta_d``, ``I``, ``I_ref``, ``h``,
            ``Av``).
        bounds: :class:`mobman_pin.results.bounds.Bound` objects; default the acceptance
            bounds.

    Returns:
        One :class:`Target` per bound, in order.
    """
    from mobman_pin.results.bounds import evaluate_bounds
    from mobman_pin.results.metrics import METRICS

    bs = default_targets() if bounds is None else bounds
    values = evaluate_bounds(run, bs)
    return [Target(b.name, target_phrase(b), METRICS[b.metric][0], float(b.limit),
                   values[f"bound.{b.name}"], values[f"pass.{b.name}"], float(b.after))
            for b in bs]


def _num(x: float | None) -> str:
    return "n/a" if x is None else f"{x:.3g}"


def format_targets(targets: Sequence[Target], *, ascii_only: bool = False,
                   duration: float | None = None) -> list[str]:
    """Aligned text lines "name  what  value  < limit unit  ok/MISSED" for a terminal.

    Args:
        targets: From :func:`evaluate_targets`.
        ascii_only: Spell Greek letters and symbols out (a terminal without UTF-8).
        duration: The run's length [s]; a target whose window starts after it says so.

    Returns:
        The lines, without trailing newlines.
    """
    rows = []
    for tg in targets:
        unit = "" if tg.unit in ("m|rad", "-") else f" {tg.unit}"
        if tg.met is None:
            verdict = ("not reached: the run is shorter than the window"
                       if duration is not None and duration < tg.after else "n/a")
        else:
            verdict = "ok" if tg.met else "MISSED"
        row = (tg.name, tg.what, _num(tg.value) + unit, f"< {tg.limit:g}{unit}", verdict)
        rows.append(tuple(_ascii(c) for c in row) if ascii_only else row)
    widths = [max(len(r[i]) for r in rows) for i in range(4)] if rows else []
    return ["  ".join(c.ljust(w) for c, w in zip(r[:4], widths, strict=True)) + "  " + r[4]
            for r in rows]

"""The oscillation check of a run: motion that keeps swinging about its reference.

A run whose motion coordinates settle has a velocity error zeta_dot - zeta_dot_d that dies out;
a lightly damped mode (a redundant arm's internal motion, a gain too high for the step) keeps it
alive. Over the second half of the run, per motion coordinate,

    rms(zeta_dot - zeta_dot_d)  >  REL * rms(zeta_dot_d) + FLOOR

is an oscillation (REL = 0.05, FLOOR = 1e-3 m/s or rad/s: a run that holds its pose has a
reference rms of zero, and a settled run has errors many decades below the floor). The error
compared is what is left after the part a gain or lag on the reference explains (the least-squares
fit of the error onto zeta_dot_d, its rate and a constant over the window): a law that tracks
with a steady gain or phase error (the paper's non-robust law) has a tracking error, which the
acceptance bounds judge, not an oscillation. Nor is an error whose main frequency is within a
factor 2 of the reference's (the law's forced response) or that makes fewer than two periods in
the window (a drift). A run shorter
than MIN_DURATION = 2 s is not checked (its second half is still the start transient). The report
gives each offending coordinate's error rms, the reference's, and the main frequency of its
error (the largest peak of its spectrum over the window).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["FLOOR", "MIN_DURATION", "REL", "oscillation_report"]

#: relative part of the threshold: a fraction of the reference velocity's rms [-]
REL = 0.05
#: absolute part of the threshold [m/s or rad/s]
FLOOR = 1.0e-3
#: shortest run checked [s]: the second half of a shorter run is still its start transient
MIN_DURATION = 2.0


def _moving(ref: np.ndarray) -> bool:
    """Whether the reference moves over the window (else the error is compared as it is)."""
    return float(np.abs(ref).max(initial=0.0)) > 0.0


def _main_frequency(x: np.ndarray, dt: float) -> float | None:
    """The largest peak of x's spectrum (its mean removed) [Hz], or None for too few samples."""
    spec = np.abs(np.fft.rfft(x - x.mean()))
    if spec.size < 2:
        return None
    return float(np.fft.rfftfreq(x.size, dt)[1 + int(np.argmax(spec[1:]))])


def _unexplained(e: np.ndarray, ref: np.ndarray, rate: np.ndarray) -> np.ndarray:
    """The error e less its least-squares fit onto ref, its rate and 1 (ref moves).

    A rate that is zero (a reference at constant speed) is left out of the fit.
    """
    cols = [c for c in (ref, rate) if float(np.abs(c).max(initial=0.0)) > 0.0]
    B = np.column_stack([*cols, np.ones_like(e)])
    coef, *_ = np.linalg.lstsq(B, e, rcond=None)
    return e - B @ coef


def oscillation_report(t: np.ndarray, zeta_dot: np.ndarray, zeta_dot_d: np.ndarray,
                       names: Sequence[str], *, rel: float = REL,
                       floor: float = FLOOR) -> dict:
    """Checks the second half of a run for sustained oscillation (module docstring).

    Args:
        t: Logged times (N,) [s].
        zeta_dot: Motion coordinate rates (N, k) [m/s or rad/s].
        zeta_dot_d: Their desired rates (N, k) [m/s or rad/s].
        names: The k motion coordinate names.
        rel: Relative threshold [-].
        floor: Absolute threshold [m/s or rad/s].

    Returns:
        ``window_s`` (the window's start and end [s]), ``coordinates`` (per name:
        ``error_rms`` (the velocity error's part the reference does not explain),
        ``reference_rms``, ``threshold``, ``frequency_Hz``, ``reference_frequency_Hz``),
        ``oscillating``
        (the names past their threshold) and ``message`` (one sentence, or "" when none).
    """
    t = np.asarray(t, float)
    zd = np.asarray(zeta_dot, float).reshape(t.size, -1)
    zdd = np.asarray(zeta_dot_d, float).reshape(t.size, -1)
    out: dict = {"window_s": None, "coordinates": {}, "oscillating": [], "message": "",
                 "rule": f"rms(zeta_dot - zeta_dot_d, less its fit onto zeta_dot_d, its rate "
                         f"and 1) > {rel:g} rms(zeta_dot_d) + {floor:g} over the second half, at a frequency "
                         f"of two periods or more in the window and not within a factor 2 of "
                         f"the reference's"}
    if t.size < 8 or t[-1] - t[0] < MIN_DURATION:
        out["rule"] += f" (not checked: the run is shorter than {MIN_DURATION:g} s)"
        return out
    w = t >= t[0] + 0.5 * (t[-1] - t[0])
    tw = t[w]
    out["window_s"] = [float(tw[0]), float(tw[-1])]
    e = zd[w] - zdd[w]
    dt = float(np.median(np.diff(tw))) if tw.size > 1 else 0.0
    for i, n in enumerate(names):
        ref = zdd[w, i]
        rate = np.gradient(ref, tw) if tw.size > 2 else np.zeros_like(ref)
        r = _unexplained(e[:, i], ref, rate) if _moving(ref) else e[:, i]
        er = float(np.sqrt(np.mean(r ** 2)))
        rr = float(np.sqrt(np.mean(ref ** 2)))
        thr = rel * rr + floor
        f = fr = None
        if er > thr and dt > 0 and tw.size > 4:
            f = _main_frequency(r, dt)
            fr = _main_frequency(ref, dt) if rr > 0 else None
        out["coordinates"][n] = {"error_rms": er, "reference_rms": rr, "threshold": thr,
                                 "frequency_Hz": f, "reference_frequency_Hz": fr}
        # an oscillation: at least two periods in the window, and not at the reference's own
        # frequency (there the error is the law's forced response: a tracking error)
        swings = f is not None and f * (tw[-1] - tw[0]) >= 2.0
        forced = f is not None and fr is not None and 0.5 * fr <= f <= 2.0 * fr
        if er > thr and swings and not forced:
            out["oscillating"].append(n)
    if out["oscillating"]:
        shown = ", ".join(
            f"{n} (velocity error rms {out['coordinates'][n]['error_rms']:.3g}, reference "
            f"{out['coordinates'][n]['reference_rms']:.3g}"
            + (f", about {out['coordinates'][n]['frequency_Hz']:.3g} Hz"
               if out['coordinates'][n]['frequency_Hz'] else "") + ")"
            for n in out["oscillating"][:6])
        more = len(out["oscillating"]) - 6
        out["message"] = (
            f"the motion keeps oscillating over t = {tw[0]:.3g}..{tw[-1]:.3g} s: {shown}"
            + (f" and {more} more" if more > 0 else "")
            + " (summary.json: oscillation). With automatic gains, raise "
              "[controller.auto] damping or lower its bandwidth; with your own gains, raise "
              "the damping ones (K_p, W) or lower K_i")
    return out

"""The oscillation check of a run: motion that keeps swinging about its reference.

A run whose motion coordinates settle has a velocity error zeta_dot - zeta_dot_d that dies out;
a lightly damped mode (a redundant arm's internal motion, a gain too high for the step) keeps it
alive. Over the second half of the run, per motion coordinate,

    rms(zeta_dot - zeta_dot_d)  >  REL * rms(zeta_dot_d) + FLOOR

is an oscillation (REL = 0.05, FLOOR = 1e-3 m/s or rad/s: a run that holds its pose has a
reference rms of zero, and a settled run has errors many decades below the floor). A run shorter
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
        ``error_rms``, ``reference_rms``, ``threshold``, ``frequency_Hz``), ``oscillating``
        (the names past their threshold) and ``message`` (one sentence, or "" when none).
    """
    t = np.asarray(t, float)
    zd = np.asarray(zeta_dot, float).reshape(t.size, -1)
    zdd = np.asarray(zeta_dot_d, float).reshape(t.size, -1)
    out: dict = {"window_s": None, "coordinates": {}, "oscillating": [], "message": "",
                 "rule": f"rms(zeta_dot - zeta_dot_d) > {rel:g} rms(zeta_dot_d) + {floor:g} "
                         f"over the second half"}
    if t.size < 8 or t[-1] - t[0] < MIN_DURATION:
        out["rule"] += f" (not checked: the run is shorter than {MIN_DURATION:g} s)"
        return out
    w = t >= t[0] + 0.5 * (t[-1] - t[0])
    tw = t[w]
    out["window_s"] = [float(tw[0]), float(tw[-1])]
    e = zd[w] - zdd[w]
    dt = float(np.median(np.diff(tw))) if tw.size > 1 else 0.0
    for i, n in enumerate(names):
        er = float(np.sqrt(np.mean(e[:, i] ** 2)))
        rr = float(np.sqrt(np.mean(zdd[w, i] ** 2)))
        thr = rel * rr + floor
        f = None
        if er > thr and dt > 0 and tw.size > 4:
            x = e[:, i] - e[:, i].mean()
            spec = np.abs(np.fft.rfft(x))
            freqs = np.fft.rfftfreq(x.size, dt)
            if spec.size > 1:
                f = float(freqs[1 + int(np.argmax(spec[1:]))])
        out["coordinates"][n] = {"error_rms": er, "reference_rms": rr, "threshold": thr,
                                 "frequency_Hz": f}
        if er > thr:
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

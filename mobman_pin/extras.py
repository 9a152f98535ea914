"""The optional extras of mobman-pin, and the check an entry point makes before it uses one.

The core (model, plant, control, simulation, replay, scenarios, and the ``simulate``,
``describe``, ``replay``, ``compose``, ``robots`` and ``scenarios`` commands) needs only the
``[project] dependencies``. Three extras add the rest:

* ``campaigns`` (dask[distributed], pyarrow, pandas): ``mobman campaign``,
  :func:`~mobman_pin.campaigns.run.run_campaign`, :func:`~mobman_pin.campaigns.table.load_results`
  and the campaign report (:func:`~mobman_pin.campaigns.report.write_report`);
* ``figures`` (matplotlib): ``mobman reproduce`` (Figures 2-10),
  :func:`~mobman_pin.figures.paper.paper_figures` and the campaign report's figures;
* ``gym`` (gymnasium, cma): the Gymnasium environment :mod:`mobman_pin.gym`
  (``mobman/ForceMotion-v0``) and its residual-policy search (CMA-ES).

``pip install 'mobman-pin[all]'`` installs all three. An entry point calls :func:`require` first,
so a missing package gives one :class:`~mobman_pin.exceptions.MissingExtraError` naming the
``pip install`` command (``error: ...`` on the command line), not an ``ImportError`` traceback
from deep inside. Nothing here imports an optional package at module level; this module uses
the standard library only (the base layer).
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping, Sequence

from mobman_pin.exceptions import MissingExtraError

__all__ = ["EXTRAS", "available", "missing", "require"]

#: Extra -> the top-level modules its packages provide (``dask[distributed]`` gives both
#: ``dask`` and ``distributed``).
EXTRAS: Mapping[str, tuple[str, ...]] = {
    "campaigns": ("dask", "distributed", "pyarrow", "pandas"),
    "figures": ("matplotlib",),
    "gym": ("gymnasium", "cma"),
}


def _extras_of(extras: str | Sequence[str]) -> list[str]:
    names = [extras] if isinstance(extras, str) else list(extras)
    unknown = [e for e in names if e not in EXTRAS]
    if unknown or not names:
        raise ValueError(f"unknown extra(s) {unknown or names}; the extras are {list(EXTRAS)}")
    return names


def missing(*modules: str) -> dict[str, str]:
    """The modules that cannot be imported, each with the reason.

    Each module is imported (a module already imported costs a dictionary look-up), so a
    package that is installed but broken counts as missing too.

    Args:
        *modules: Top-level module names (``"pyarrow"``).

    Returns:
        Module -> ``"not installed"`` or ``"fails to import (<error>)"``, for the modules that
        do not import; empty when all do.
    """
    out: dict[str, str] = {}
    for name in modules:
        try:
            importlib.import_module(name)
        except ModuleNotFoundError as e:
            out[name] = ("not installed" if e.name == name
                         else f"fails to import ({type(e).__name__}: {e})")
        except Exception as e:  # an installed but broken package (ImportError, version clash)
            out[name] = f"fails to import ({type(e).__name__}: {e})"
    return out


def available(extra: str) -> bool:
    """Whether every module of an extra (:data:`EXTRAS`) imports."""
    return not missing(*EXTRAS[_extras_of(extra)[0]])


def require(extras: str | Sequence[str], *modules: str, what: str = "this",
            hints: Mapping[str, str] | None = None) -> None:
    """Raises unless the modules an entry point needs from one or more extras import.

    Args:
        extras: The extra (``"campaigns"``) or extras (``("campaigns", "figures")``).
        *modules: The modules needed, each from one of ``extras`` (default: all of their
            modules, :data:`EXTRAS`).
        what: The entry point, the subject of the message (``"mobman campaign"``).
        hints: Extra -> a sentence added to the message when that extra is missing (``{
            "figures": "or pass --no-report"}``).

    Raises:
        MissingExtraError: When a module does not import; its message names only the extras
            whose modules are missing and the command that installs them, e.g. ``mobman
            campaign needs the 'campaigns' extra: pip install 'mobman-pin[campaigns]'
            (not installed: dask, pyarrow)``.
        ValueError: An unknown extra, or a module that is not one of theirs.
    """
    names = _extras_of(extras)
    wanted = list(modules) or [m for e in names for m in EXTRAS[e]]
    owner: dict[str, str] = {}
    for m in wanted:
        found = [e for e in names if m in EXTRAS[e]]
        if not found:
            raise ValueError(f"module {m!r} is not in the extras {names} ({dict(EXTRAS)})")
        owner[m] = found[0]
    gone = missing(*wanted)
    if not gone:
        return
    need = [e for e in names if any(owner[m] == e for m in gone)]
    notes = [h for e, h in (hints or {}).items() if e in need]
    raise MissingExtraError(what, need, gone, " ".join(notes))

"""scipy's LAPACK wrappers, imported on first use.

``scipy.linalg`` takes 0.2-0.6 s to import, which the compiled engine's path (and ``mobman
--help``) does not need; the python engine calls these wrappers directly (LAPACK gesv is ~4x
faster than numpy.linalg.solve on its small matrices). ``lapack.dgesv`` etc. are scipy's
functions: the first access imports ``scipy.linalg.lapack`` and caches the function on the
object, so later calls cost one attribute lookup.
"""

from __future__ import annotations

from typing import Any

__all__ = ["lapack"]


class _LazyLapack:
    """Attribute access -> ``scipy.linalg.lapack.<name>``, imported once."""

    def __getattr__(self, name: str) -> Any:
        if name.startswith("__"):
            raise AttributeError(name)
        from scipy.linalg import lapack as _scipy_lapack

        fn = getattr(_scipy_lapack, name)
        setattr(self, name, fn)
        return fn


lapack: Any = _LazyLapack()

"""Lazy re-exports for package ``__init__`` modules (PEP 562).

``import mobman_pin`` and ``mobman --help`` must stay fast, so a package names its public API
in a table (name -> submodule) and imports the submodule only when a name is first used.
Type checkers see the real imports under ``if TYPE_CHECKING:`` in the package itself.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Mapping
from typing import Any

__all__ = ["lazy_exports"]


def lazy_exports(package: str, exports: Mapping[str, str]
                 ) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """Module ``__getattr__`` and ``__dir__`` functions that import exports on first use.

    Args:
        package: The package's ``__name__``.
        exports: Public name -> module that defines it, relative to the package (``".robot"``)
            or absolute; an entry ``"name": ".module:attr"`` exports ``attr`` as ``name``.

    Returns:
        ``(__getattr__, __dir__)`` to assign in the package's namespace.
    """

    def __getattr__(name: str) -> Any:
        target = exports.get(name)
        if target is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        module_name, _, attr = target.partition(":")
        value = getattr(importlib.import_module(module_name, package), attr or name)
        setattr(sys.modules[package], name, value)  # later lookups skip __getattr__
        return value

    def __dir__() -> list[str]:
        return sorted(set(vars(sys.modules[package])) | set(exports))

    return __getattr__, __dir__

"""The controller loader: the controller a scenario names, found, checked and constructed.

``[controller] name`` is a built-in name (:data:`mobman_pin.controllers.CONTROLLERS`),
``"package.module:Class"``, ``"file.py:Class"`` (a path relative to the scenario file) or the
name of an entry point in the group :data:`ENTRY_POINT_GROUP`. The class (or factory) is
constructed with the entries of ``[controller.gains]`` and ``[controller.options]`` as keyword
arguments, ``Class(K_p=4.0, some_option=True)``, the built-in controllers included. Before the
call each entry is checked against the constructor's signature (:func:`constructor_keywords`):
a name it does not accept, a name given as both a gain and an option, or a required argument
not given is a :class:`~mobman_pin.exceptions.ScenarioError` naming the dotted key
(``controller.gains.K_pp``), with a did-you-mean and what the constructor does accept; a
constructor with ``**kwargs`` accepts every name (and checks them itself).

User code is contained (docs/usage.md, "Where controller code may come from"): a file is found
relative to the scenario's folder and must lie inside it (``[controller] allow_outside`` to
allow another place); any error of an import, an entry point or a constructor, ``SystemExit``
included, is a :class:`~mobman_pin.exceptions.ControllerError` naming the controller and the
cause, with the innermost of the user's own frames (:func:`mobman_pin.sim.faults.user_frames`);
what was loaded is a :class:`~mobman_pin.control.interface.ControllerSource`
(:func:`controller_source`).
"""

from __future__ import annotations

import importlib
import importlib.util
import inspect
import os
import sys
from collections.abc import Callable, Mapping
from pathlib import Path
from types import ModuleType
from typing import Any

from mobman_pin.control.interface import Controller, ControllerSource
from mobman_pin.controllers import CONTROLLERS, FAMILY
from mobman_pin.exceptions import ControllerError, ScenarioError, near_names
from mobman_pin.sim.faults import exception_text, user_frames

__all__ = ["ENTRY_POINT_GROUP", "ControllerSource", "check_automatic_gains", "constructor_keywords",
           "controller_file", "controller_for_scenario", "controller_source", "locate_controller",
           "make_controller", "resolve_controller", "shared_keywords"]

ENTRY_POINT_GROUP = "mobman_pin.controllers"

Factory = Callable[..., Controller]


def _cause(e: BaseException, controller: object = None) -> str:
    """An exception in one line: ``Type: message (file.py:LINE in NAME)``.

    The frame is the innermost of the user's (none when the error has no frame of the user's).
    """
    if isinstance(e, SystemExit):
        what = f"SystemExit: {exception_text(e)}"
    else:
        text = " ".join(exception_text(e).split())  # a broken __str__ does not raise here
        what = f"{type(e).__name__}: {text[:300]}" if text else type(e).__name__
    frames = user_frames(e.__traceback__, controller)
    return f"{what} ({frames[-1]})" if frames else what


def controller_source(controller: object) -> ControllerSource | None:
    """Where a controller built by name came from (None for one built otherwise)."""
    src = getattr(controller, "mobman_source", None)
    return src if isinstance(src, ControllerSource) else None


# ------------------------------------------------------------------ where a controller comes from


def _outside(name: str, raw: Path, path: Path, base: Path, scenario: bool) -> ControllerError:
    lexical = Path(os.path.normpath(base / raw))
    how = ("an absolute path" if raw.is_absolute() else
           "through a symbolic link" if lexical.is_relative_to(base) else "through '..'")
    folder = "the scenario's folder" if scenario else "the working directory"
    return ControllerError(
        f"controller {name!r}: the file {path} is outside {folder} {base} ({how}); a "
        f"scenario loads controller files only from its own folder and its subfolders, so "
        f"that the code it runs travels with it. Move the file there, set [controller] "
        f"allow_outside = true in the scenario, or install the controller as a package "
        f"('package.module:Class') or an entry point of the group {ENTRY_POINT_GROUP!r}")


def controller_file(name: str, where: str, base_dir: str | Path | None,
                    allow_outside: bool) -> Path:
    """The file of a ``"file.py:Class"`` name, checked against the folder policy.

    Args:
        name: The controller's name as given (for the messages).
        where: Its file part (``"file.py"``), relative to ``base_dir`` or absolute.
        base_dir: The scenario's folder (None: the working directory).
        allow_outside: Accept a file outside ``base_dir``.

    Returns:
        The file's absolute path (symbolic links resolved).

    Raises:
        ControllerError: The file is outside ``base_dir`` (saying how to allow it) or missing.
    """
    raw = Path(where)
    base = Path(base_dir) if base_dir is not None else Path.cwd()
    base = base.resolve()
    path = (raw if raw.is_absolute() else base / raw).resolve()
    if not allow_outside and not path.is_relative_to(base):
        raise _outside(name, raw, path, base, base_dir is not None)
    if not path.is_file():
        raise ControllerError(f"controller {name!r}: no file {path}")
    return path


#: file -> (mtime [ns], size [bytes], module): a file is executed once until it changes
_FILES: dict[Path, tuple[int, int, ModuleType]] = {}


def _load_file(path: Path) -> ModuleType:
    """Executes a controller file as a module (once until the file changes)."""
    st = path.stat()
    known = _FILES.get(path)
    if known is not None and known[:2] == (st.st_mtime_ns, st.st_size):
        return known[2]
    import hashlib

    stem = "".join(c if c.isalnum() else "_" for c in path.stem)
    digest = hashlib.sha1(str(path).encode("utf-8", "surrogateescape")).hexdigest()[:10]
    modname = f"mobman_user_{stem}_{digest}"  # two files of one name do not collide
    spec = importlib.util.spec_from_file_location(modname, path)
    if spec is None or spec.loader is None:
        raise ControllerError(f"cannot import controller file {path}")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[modname] = mod
    try:
        spec.loader.exec_module(mod)
    except BaseException:
        sys.modules.pop(modname, None)
        raise
    _FILES[path] = (st.st_mtime_ns, st.st_size, mod)
    return mod


def _module_file(obj: object) -> str | None:
    mod = sys.modules.get(getattr(obj, "__module__", "") or "")
    file = getattr(mod, "__file__", None)
    return str(Path(file).resolve()) if file else None


def locate_controller(name: str, base_dir: str | Path | None = None, *,
                      allow_outside: bool = False) -> tuple[Factory, ControllerSource]:
    """The factory of a controller name, and where it came from.

    Args:
        name: a built-in name, ``"module:Class"``, ``"file.py:Class"`` (relative to
            ``base_dir``) or the name of an entry point of the group ``mobman_pin.controllers``.
        base_dir: the folder a ``file.py`` is found in and must lie inside (after ``..`` and
            symbolic links), e.g. the scenario's folder (None: the working directory).
        allow_outside: accept a ``file.py`` outside ``base_dir`` (``[controller]
            allow_outside``).

    Returns:
        (factory, source).

    Raises:
        ControllerError: the name cannot be resolved, with what was tried; a file outside
            ``base_dir``, saying how to allow it; any error of the import or of the entry
            point's loading (``SystemExit`` included), naming the controller and the cause.
    """
    if name in CONTROLLERS:
        return CONTROLLERS[name], ControllerSource(name, "built-in", name)
    if ":" in name:
        where, _, attr = name.rpartition(":")
        path: Path | None = None
        try:
            if where.endswith(".py"):
                path = controller_file(name, where, base_dir, allow_outside)
                mod = _load_file(path)
            else:
                mod = importlib.import_module(where)
        except ControllerError:
            raise
        except KeyboardInterrupt:
            raise
        except BaseException as e:  # the user's module: any error, sys.exit() too
            raise ControllerError(f"controller {name!r}: importing {where!r} failed: "
                                  f"{_cause(e)}") from e
        obj = getattr(mod, attr, None)
        if obj is None or not callable(obj):
            raise ControllerError(f"controller {name!r}: {where!r} has no class or factory "
                                  f"{attr!r}")
        file = str(path) if path is not None else _module_file(obj) or getattr(mod, "__file__", None)
        return obj, ControllerSource(name, "file" if path is not None else "module", attr, file)
    from importlib.metadata import entry_points

    try:
        found = [ep for ep in entry_points(group=ENTRY_POINT_GROUP) if ep.name == name]
    except Exception as e:  # pragma: no cover - broken installed metadata
        raise ControllerError(f"controller {name!r}: reading the entry points of the group "
                              f"{ENTRY_POINT_GROUP!r} failed: {_cause(e)}") from e
    if found:
        ep = found[0]
        dist = getattr(getattr(ep, "dist", None), "name", None)
        what = f"the entry point {ep.name} = {ep.value!r}" + (f" of {dist}" if dist else "")
        try:
            obj = ep.load()
        except KeyboardInterrupt:
            raise
        except BaseException as e:  # a missing module, ImportError, AttributeError, sys.exit()
            raise ControllerError(f"controller {name!r}: loading {what} failed: "
                                  f"{_cause(e)}") from e
        if not callable(obj):
            raise ControllerError(f"controller {name!r}: {what} is a {type(obj).__name__}, "
                                  "not a class or factory")
        return obj, ControllerSource(name, "entry point", ep.value.rpartition(":")[2] or name,
                                     _module_file(obj))
    near = near_names(name, sorted(CONTROLLERS), n=3)
    hint = f"did you mean {', '.join(map(repr, near))}? " if near else ""
    raise ControllerError(
        f"unknown controller {name!r}; {hint}built-in: {', '.join(sorted(CONTROLLERS))}; or name "
        f"your own as 'package.module:Class', 'file.py:Class' (relative to the scenario file) "
        f"or an entry point in the group {ENTRY_POINT_GROUP!r}")


def resolve_controller(name: str, base_dir: str | Path | None = None, *,
                       allow_outside: bool = False) -> Factory:
    """The factory of a controller name (:func:`locate_controller` without the source).

    Args:
        name: a built-in name, ``"module:Class"``, ``"file.py:Class"`` (relative to
            ``base_dir``) or the name of an entry point of the group ``mobman_pin.controllers``.
        base_dir: the folder a ``file.py`` is found in and must lie inside, e.g. the
            scenario's folder (None: the working directory).
        allow_outside: accept a ``file.py`` outside ``base_dir``.

    Raises:
        ControllerError: the name cannot be resolved, with what was tried (see
            :func:`locate_controller`).
    """
    return locate_controller(name, base_dir, allow_outside=allow_outside)[0]


# ------------------------------------------------------------------ the constructor's keywords

_NAMED = (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)


def _signature(factory: Factory) -> inspect.Signature | None:
    try:
        return inspect.signature(factory)
    except (TypeError, ValueError):  # a callable without a signature: the call itself says
        return None


def _where(factory: Factory) -> str:
    """``the constructor MyController (my_controller.py:12)``: what is called, and where."""
    for n, f in CONTROLLERS.items():
        if f is factory:
            return f"the built-in controller {n!r}"
    fn = getattr(factory, "__init__", None) if inspect.isclass(factory) else factory
    what = getattr(factory, "__qualname__", None) or type(factory).__name__
    code = getattr(inspect.unwrap(fn), "__code__", None) if callable(fn) else None
    if code is None:
        return f"the constructor {what}"
    return f"the constructor {what} ({os.path.basename(code.co_filename)}:{code.co_firstlineno})"


def constructor_keywords(name: str, factory: Factory, gains: Mapping[str, Any],
                         options: Mapping[str, Any], source: str | None = None) -> dict:
    """The keyword arguments a controller is constructed with: its gains and options, checked.

    Each entry of ``[controller.gains]`` and ``[controller.options]`` becomes one keyword
    argument of the constructor. Checked against the constructor's signature: every name must
    be a parameter it takes by keyword (unless it takes ``**kwargs``), no name may be both a
    gain and an option, and every parameter without a default must be given.

    Args:
        name: The controller's name in the scenario (for the messages).
        factory: The class or factory (:func:`locate_controller`).
        gains: ``[controller.gains]``: name -> value.
        options: ``[controller.options]``: name -> value.
        source: The scenario file, named in the errors (None: none).

    Returns:
        The keyword arguments (gains and options in one dict).

    Raises:
        ScenarioError: naming the dotted key (``controller.gains.K_pp``): a name the
            constructor does not take (with a did-you-mean and the names it takes), a name
            that is both a gain and an option, or a required argument not given.
    """
    shared = sorted(set(gains) & set(options))
    if shared:
        k = shared[0]
        raise ScenarioError(
            f"controller.options.{k}",
            f"is also given as a gain (controller.gains.{k}); the gains and options of "
            f"controller {name!r} both reach its constructor as keyword arguments, so a name "
            f"can be only one of them: remove one", source)
    kwargs = {**gains, **options}
    sig = _signature(factory)
    if sig is None:
        return kwargs
    params = sig.parameters
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()):
        return kwargs  # **kwargs: every name is accepted (the constructor checks them)
    takes = [n for n, p in params.items() if p.kind in _NAMED]
    who = _where(factory)
    takes_text = f"{who} takes {', '.join(takes) if takes else 'no keyword arguments'}"
    for table, entries in (("gains", gains), ("options", options)):
        for k in entries:
            if k not in takes:
                near = near_names(k, takes, n=3)
                hint = f"did you mean {', '.join(map(repr, near))}? " if near else ""
                raise ScenarioError(
                    f"controller.{table}.{k}",
                    f"controller {name!r} does not accept the keyword argument {k!r}; {hint}"
                    f"{takes_text} (each entry of [controller.gains] and [controller.options] "
                    f"is passed to it by name)", source)
    missing = [n for n, p in params.items()
               if p.default is inspect.Parameter.empty and n not in kwargs
               and p.kind is not inspect.Parameter.VAR_POSITIONAL]
    if missing:
        raise ScenarioError(
            "controller.gains",
            f"controller {name!r} requires the argument(s) {', '.join(missing)} that the "
            f"scenario does not give; give them in [controller.gains] or [controller.options] "
            f"(entries are passed to the constructor by name), or give them defaults in "
            f"{who}", source)
    return kwargs


def check_automatic_gains(sc: Any) -> None:
    """Refuses ``gains = "auto"`` (or a gain given as ``"auto"``) for a controller without them.

    Gains are sized from the model (:mod:`mobman_pin.controllers.autogains`) for the built-in
    controllers only.

    Args:
        sc: The :class:`~mobman_pin.scenarios.specs.Scenario`.

    Raises:
        ScenarioError: at ``controller.gains`` (or ``controller.gains.NAME``), naming the
            controller and the keyword arguments its constructor takes.
    """
    ctl = sc.controller
    if not ctl.auto_gains or ctl.name in CONTROLLERS:
        return
    source = str(sc.path) if getattr(sc, "path", None) else None
    key = "controller.gains" if "*" in ctl.auto_gains else f"controller.gains.{ctl.auto_gains[0]}"
    base = Path(sc.path).parent if getattr(sc, "path", None) else None
    try:
        factory, _ = locate_controller(ctl.name, base, allow_outside=ctl.allow_outside)
    except ControllerError as e:
        raise ScenarioError("controller.name", str(e), source) from None
    sig = _signature(factory)
    takes = [n for n, p in sig.parameters.items() if p.kind in _NAMED] if sig else []
    what = f" ({_where(factory)} takes {', '.join(takes)})" if takes else ""
    raise ScenarioError(
        key, f'"auto" sizes the gains of the built-in controllers '
             f'({", ".join(sorted(CONTROLLERS))}) only; controller {ctl.name!r} has no automatic '
             f"gains: give its gains as numbers in [controller.gains]{what}", source)


# ------------------------------------------------------------------ building


def make_controller(name: str, gains: Mapping | None = None, options: Mapping | None = None,
                    base_dir: str | Path | None = None, *, allow_outside: bool = False,
                    source: str | None = None) -> Controller:
    """Build a controller by name (see :func:`locate_controller`) from its gains and options.

    The class (or factory) is called with the gains and options as keyword arguments,
    ``Class(**gains, **options)``, after :func:`constructor_keywords` checked them.

    Args:
        name: the controller's name.
        gains: its gains (``[controller.gains]``), name -> value.
        options: its options (``[controller.options]``), name -> value.
        base_dir: the folder a ``file.py`` is found in and must lie inside.
        allow_outside: accept a ``file.py`` outside ``base_dir``.
        source: the scenario file, named in the errors.

    Returns:
        The controller; :func:`controller_source` gives where it came from.

    Raises:
        ScenarioError: an unknown name, a file that is missing or outside ``base_dir``, an
            import that failed (key ``controller.name``); a gain or option the constructor
            does not take, one given twice or a required one missing (its dotted key).
        GainError: a gain value a built-in controller refuses.
        ControllerError: a user's controller whose constructor raised (any error,
            ``SystemExit`` included), or that is not a Controller.
    """
    try:
        factory, where = locate_controller(name, base_dir, allow_outside=allow_outside)
    except ControllerError as e:
        raise ScenarioError("controller.name", str(e), source) from None
    kwargs = constructor_keywords(name, factory, dict(gains or {}), dict(options or {}), source)
    if where.kind == "built-in":
        ctrl = factory(**kwargs)
    else:
        try:
            ctrl = factory(**kwargs)
        except KeyboardInterrupt:
            raise
        except TypeError as e:
            if e.__traceback__ is not None and e.__traceback__.tb_next is None:
                # raised at the call itself (a callable whose signature is not inspectable)
                raise ControllerError(f"controller {name!r} cannot be constructed with the "
                                      f"keyword arguments {sorted(kwargs)} (the entries of "
                                      f"[controller.gains] and [controller.options]): "
                                      f"{e}") from e
            raise ControllerError(f"controller {name!r}: constructing it failed: "
                                  f"{_cause(e)}") from e
        except BaseException as e:  # any error of the user's constructor, sys.exit() too
            raise ControllerError(f"controller {name!r}: constructing it failed: "
                                  f"{_cause(e)}") from e
    if not isinstance(ctrl, Controller):
        raise ControllerError(f"controller {name!r} built a {type(ctrl).__name__}, not a "
                              "mobman_pin.control.interface.Controller")
    if where.kind != "built-in":
        try:
            ctrl.mobman_source = where
        except (AttributeError, TypeError):  # __slots__: the source is not recorded
            pass
    return ctrl


def controller_for_scenario(name: str | None, scenario: Any) -> Controller:
    """Controller ``name`` (default: the scenario's) for a scenario.

    The scenario's gains and options are written for its own controller; they are passed to
    controllers of the same family (the robust law and its variants share gain names and
    meanings), each getting those its constructor takes (``robust_printed`` has no
    ``force_law`` option). A controller of another family (e.g. "pd" for a "robust" scenario)
    gets its own defaults, so that a shared name such as K_p is not silently reinterpreted. A
    controller file is found relative to the scenario's folder and must lie inside it unless
    the scenario sets ``[controller] allow_outside = true``.

    Args:
        name: The controller's name, or None for the scenario's.
        scenario: The :class:`~mobman_pin.scenarios.specs.Scenario`.

    Returns:
        The controller.

    Raises:
        ScenarioError, GainError, ControllerError: as :func:`make_controller`.
    """
    ctl = scenario.controller
    name = name or ctl.name
    path = getattr(scenario, "path", None)
    source = str(path) if path else None
    keep = shared_keywords(name, ctl.name)
    gains = {k: v for k, v in ctl.gains.items() if keep is None or k in keep}
    options = {k: v for k, v in ctl.options.items() if keep is None or k in keep}
    return make_controller(name, gains, options, base_dir=Path(path).parent if path else None,
                           allow_outside=bool(getattr(ctl, "allow_outside", False)),
                           source=source)


def shared_keywords(name: str, own: str) -> frozenset[str] | None:
    """Which of a scenario's gains and options controller ``name`` gets.

    The scenario's gains and options are written for its own controller, ``own``.

    Args:
        name: The controller that runs.
        own: The scenario's ``[controller] name``.

    Returns:
        None for all of them (``name`` is the scenario's own controller); for another built-in
        controller of the same family (:data:`mobman_pin.controllers.FAMILY`), the keyword
        arguments its constructor takes; else the empty set (its own defaults).
    """
    if name == own:
        return None
    if name in FAMILY and FAMILY.get(name) == FAMILY.get(own):
        sig = _signature(CONTROLLERS[name])
        return frozenset(sig.parameters) if sig is not None else frozenset()
    return frozenset()

"""Controllers built on mobman_pin, composed from laws (installed as ``mobman_pin.controllers``).

The built-in controllers are compositions of a motion law, a force law and a drive
(:mod:`.laws`) in a :class:`~.hybrid.HybridController`:

============================  =================  ======================  ===================
name                          motion law         force law               drive (current loop)
============================  =================  ======================  ===================
``robust`` (Theorem 5.1)      RobustMotionLaw    option ``force_law``    robust
``nonrobust``                 PassivityMotionLaw option ``force_law``    p
``computed_torque``           ComputedTorque     option ``force_law``    p
``robust_printed``            RobustMotionLaw    PrintedForceLaw         robust
``boundary_layer``            RobustMotionLaw    BoundaryLayerForceLaw   robust
``pd``                        PDMotionLaw        NominalForceLaw, K_f=0  p, no command filter
============================  =================  ======================  ===================

``force_law`` is "nominal" (:class:`NominalForceLaw`, default), "boundary_layer"
(:class:`BoundaryLayerForceLaw`) or "printed" (:class:`PrintedForceLaw`); the options
``robust_motion`` and ``robust_voltage`` (bools) swap the robust motion law and the robust
current loop for their plain counterparts, and ``current_loop`` ("robust", "p", "pi", "voltage")
chooses the drive's loop directly.

A controller of your own is named in a scenario as ``"package.module:Class"``, as
``"file.py:Class"`` (a path relative to the scenario file), or by the name of an entry point
in the group ``mobman_pin.controllers``; it is constructed as ``Class(gains=..., options=...)``.

User code is contained (docs/usage.md, "Where controller code may come from"): a file is
found relative to the scenario's folder and must lie inside it (``[controller] allow_outside``
to allow another place); any error of an import, an entry point or a constructor,
``SystemExit`` included, is a :class:`~mobman_pin.exceptions.ControllerError` naming the
controller and the cause; what was loaded is a :class:`ControllerSource`
(:func:`controller_source`).
"""

from __future__ import annotations

if __name__ != "mobman_pin.controllers":  # e.g. `import controllers` from the repository root
    raise ImportError(
        f"this folder is the package mobman_pin.controllers, imported here as {__name__!r}: "
        "import mobman_pin.controllers instead (a second name would give a second copy of "
        "every controller class, which the compiled engine does not recognize)")

import functools
import importlib
import importlib.util
import os
import sys
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType, TracebackType

from mobman_pin.control import Controller
from mobman_pin.controllers.hybrid import HybridController
from mobman_pin.controllers.laws import (
    BoundaryLayerForceLaw,
    ComputedTorqueMotionLaw,
    CurrentDrive,
    DeltaSchedule,
    ForceLaw,
    Law,
    MotionLaw,
    NominalForceLaw,
    PassivityMotionLaw,
    PDMotionLaw,
    PrintedForceLaw,
    RobustMotionLaw,
)
from mobman_pin.exceptions import ControllerError, GainError, ScenarioError

__all__ = [
    "CONTROLLERS",
    "ENTRY_POINT_GROUP",
    "FAMILY",
    "ControllerSource",
    "HybridController",
    "controller_file",
    "controller_for_scenario",
    "controller_source",
    "locate_controller",
    "make_controller",
    "resolve_controller",
    "user_frames",
]

ENTRY_POINT_GROUP = "mobman_pin.controllers"
FORCE_LAWS: dict[str, type[ForceLaw]] = {"nominal": NominalForceLaw,
                                         "boundary_layer": BoundaryLayerForceLaw,
                                         "printed": PrintedForceLaw}
_ROBUST_FAMILY_LAWS: tuple[type[Law], ...] = (RobustMotionLaw, ComputedTorqueMotionLaw, *FORCE_LAWS.values(),
                       CurrentDrive, DeltaSchedule)
#: gain names shared by the robust family (robust, nonrobust, computed torque, variants)
ROBUST_FAMILY_GAINS = frozenset().union(*(law.GAINS for law in _ROBUST_FAMILY_LAWS))

Factory = Callable[..., Controller]


def _options(options: Mapping | None, allowed: dict[str, object], name: str) -> dict:
    opts = dict(allowed)
    given = dict(options or {})
    unknown = sorted(set(given) - set(allowed))
    if unknown:
        raise GainError("options", f"unknown options {unknown} for controller {name!r}; known: "
                        f"{sorted(allowed)}")
    opts.update(given)
    return opts


def _robust_family(name: str, motion: str, *, robust_motion: bool, robust_voltage: bool,
                   force_law: str | None = None, **force_defaults) -> Factory:
    """A factory of the robust family. ``force_law`` fixed (not an option) when given."""

    def build(gains: Mapping | None = None, options: Mapping | None = None) -> Controller:
        allowed: dict[str, object] = {"robust_motion": robust_motion,
                                      "robust_voltage": robust_voltage, "current_loop": None}
        if force_law is None:
            allowed["force_law"] = "nominal"
        given = {k: v for k, v in dict(options or {}).items()
                 if not (force_law is not None and k == "force_law")}
        o = _options(given, allowed, name)
        fl = force_law or str(o["force_law"])
        if fl not in FORCE_LAWS:
            raise GainError("force_law", f"must be one of {tuple(FORCE_LAWS)}, got {fl!r}")
        g = dict(gains or {})
        m: MotionLaw
        if motion == "computed_torque":
            m = ComputedTorqueMotionLaw(g)
        elif bool(o["robust_motion"]):
            m = RobustMotionLaw(g)
        else:
            m = PassivityMotionLaw(g)
        f = FORCE_LAWS[fl](g, **{k: v for k, v in force_defaults.items()
                                 if k in FORCE_LAWS[fl].GAINS})
        loop = o["current_loop"] or ("robust" if bool(o["robust_voltage"]) else "p")
        if loop not in CurrentDrive.LOOPS:
            raise GainError("current_loop", f"must be one of {CurrentDrive.LOOPS}, got {loop!r}")
        return HybridController(m, f, CurrentDrive(g, loop=str(loop)), DeltaSchedule(g),
                                name=name, accept=ROBUST_FAMILY_GAINS)

    build.__doc__ = f"The {name!r} controller (see the module docstring)."
    return build


def _pd(gains: Mapping | None = None, options: Mapping | None = None) -> Controller:
    """The ``"pd"`` controller: PD motion, nominal force law with integral, P current loop.

    The motion law is PD with nominal gravity compensation; the force law is the nominal one
    with an integral term and no proportional force gain (K_f = 0, K_fI = 20 [1/s]); the
    current loop is P, without command filter. Gains: K_p, K_v (per motion coordinate), K_fI
    (per contact), K_d [V/A].
    """
    if options:
        raise GainError("options", f"the pd controller takes no options, got {sorted(options)}")
    g = dict(gains or {})
    return HybridController(PDMotionLaw(g), NominalForceLaw(g, K_f=0.0, K_fI=20.0),
                            CurrentDrive(g, loop="p", tau_filter=0.0), name="pd")


CONTROLLERS: dict[str, Factory] = {
    "pd": _pd,
    "robust": _robust_family("robust", "robust", robust_motion=True, robust_voltage=True),
    "nonrobust": _robust_family("nonrobust", "robust", robust_motion=False,
                                robust_voltage=False),
    "computed_torque": _robust_family("computed_torque", "computed_torque", robust_motion=False,
                                      robust_voltage=False, K_fI=20.0),
    "robust_printed": _robust_family("robust_printed", "robust", robust_motion=True,
                                     robust_voltage=True, force_law="printed"),
    "boundary_layer": _robust_family("boundary_layer", "robust", robust_motion=True,
                                     robust_voltage=True, force_law="boundary_layer"),
}
#: each built-in controller's family (controllers of one family share their gains)
FAMILY = {n: ("pd" if n == "pd" else "robust") for n in CONTROLLERS}


# ------------------------------------------------------------------ whose code is whose

#: the innermost user frames kept in a message (it stays one short paragraph)
MAX_FRAMES = 6


@functools.lru_cache(maxsize=1)
def _package_roots() -> tuple[Path, ...]:
    """The folders of mobman_pin's own code (this folder resolved: a symlink in the source)."""
    import mobman_pin

    pkg = Path(mobman_pin.__file__).resolve().parent
    return tuple(dict.fromkeys((pkg, Path(__file__).resolve().parent)))


@functools.lru_cache(maxsize=1)
def _library_roots() -> tuple[Path, ...]:
    """The folders of the standard library and the installed packages (site-packages)."""
    import site
    import sysconfig

    paths = sysconfig.get_paths()
    found = [paths.get(k) for k in ("stdlib", "platstdlib", "purelib", "platlib")]
    try:
        found += list(site.getsitepackages()) + [site.getusersitepackages()]
    except AttributeError:  # pragma: no cover - a virtualenv's old site module
        pass
    out: list[Path] = []
    for f in found:
        if f:
            try:
                out.append(Path(f).resolve())
            except OSError:  # pragma: no cover
                pass
    return tuple(dict.fromkeys(out))


@functools.lru_cache(maxsize=512)
def _resolved(filename: str) -> Path | None:
    if filename.startswith("<"):  # <frozen importlib._bootstrap>, <string>, <stdin>
        return None
    try:
        return Path(filename).resolve()
    except (OSError, ValueError):  # pragma: no cover
        return None


def _under(path: Path, roots: Iterable[Path]) -> bool:
    return any(path == r or path.is_relative_to(r) for r in roots)


def _is_user_file(filename: str, own: tuple[Path, ...]) -> bool:
    """Whether a frame's file is the user's.

    It is not when the file is mobman_pin's, the standard library's or an installed package's
    (except the controller's own package, ``own``), or frozen.
    """
    if filename.startswith("<frozen"):
        return False
    p = _resolved(filename)
    if p is None:  # <string>, <stdin>, a notebook's cell: code the user typed
        return True
    if own and _under(p, own):
        return True
    return not (_under(p, _package_roots()) or _under(p, _library_roots()))


def _own_roots(controller: object) -> tuple[Path, ...]:
    """The source of the controller's classes (and its laws'), when a package of its own."""
    out: list[Path] = []
    for obj in (controller, *(getattr(controller, "laws", None) or ())):
        top = type(obj).__module__.partition(".")[0]
        if top in ("mobman_pin", "builtins"):
            continue
        file = getattr(sys.modules.get(top), "__file__", None)
        if file:
            p = Path(file).resolve()
            out.append(p.parent if p.name == "__init__.py" else p)
    return tuple(out)


def user_frames(tb: TracebackType | None, controller: object = None) -> list[str]:
    """The user's own frames of a traceback, innermost last, as ``"file.py:LINE in NAME"``.

    A frame is the user's when its file is neither in the mobman_pin package (with its
    controllers folder) nor in the standard library or site-packages, except that the package
    a controller's class comes from is the user's even when installed. At most
    :data:`MAX_FRAMES` are kept (the innermost).

    Args:
        tb: The traceback.
        controller: The controller whose code ran (its own package counts as the user's).

    Returns:
        The frames, formatted.
    """
    import traceback

    own = _own_roots(controller) if controller is not None else ()
    frames = [f"{os.path.basename(fs.filename)}:{fs.lineno} in {fs.name}"
              for fs in traceback.extract_tb(tb) if _is_user_file(fs.filename, own)]
    return frames[-MAX_FRAMES:]


def _cause(e: BaseException, controller: object = None) -> str:
    """An exception in one line: ``Type: message (file.py:LINE in NAME)``.

    The frame is the innermost of the user's (none when the error has no frame of the user's).
    """
    if isinstance(e, SystemExit):
        what = f"SystemExit: sys.exit({'' if e.code is None else repr(e.code)}) was called"
    else:
        text = " ".join(str(e).split())
        what = f"{type(e).__name__}: {text[:300]}" if text else type(e).__name__
    frames = user_frames(e.__traceback__, controller)
    return f"{what} ({frames[-1]})" if frames else what


# ------------------------------------------------------------------ where a controller comes from


@dataclass(frozen=True)
class ControllerSource:
    """Where a controller named in a scenario came from.

    Attributes:
        spec: The name as given (``"my_controller.py:MyController"``).
        kind: ``"built-in"``, ``"file"``, ``"module"`` or ``"entry point"``.
        attr: The class or factory (``"MyController"``).
        path: The absolute path of the file its code was loaded from, or None (a built-in).
    """

    spec: str
    kind: str
    attr: str
    path: str | None = None

    def line(self) -> str:
        """The announcement ``controller: loaded Class from /abs/path/file.py``."""
        return f"controller: loaded {self.attr} from {self.path or 'mobman_pin (built-in)'}"

    def to_dict(self) -> dict:
        """As summary.json's ``controller_source``."""
        return {"spec": self.spec, "kind": self.kind, "class": self.attr, "path": self.path}


def controller_source(controller: object) -> ControllerSource | None:
    """Where a controller built by name came from (None for one built otherwise)."""
    src = getattr(controller, "_mobman_source", None)
    return src if isinstance(src, ControllerSource) else None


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
    """The file of a ``"file.py:Class"`` name, checked against the folder policy."""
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
    from mobman_pin.exceptions import near_names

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


def make_controller(name: str, gains: Mapping | None = None, options: Mapping | None = None,
                    base_dir: str | Path | None = None, *,
                    allow_outside: bool = False) -> Controller:
    """Build a controller by name (see :func:`locate_controller`) from its gains and options.

    Args:
        name: the controller's name.
        gains: its gains.
        options: its options.
        base_dir: the folder a ``file.py`` is found in and must lie inside.
        allow_outside: accept a ``file.py`` outside ``base_dir``.

    Returns:
        The controller; :func:`controller_source` gives where it came from.

    Raises:
        ScenarioError: an unknown name, a file that is missing or outside ``base_dir``, an
            import that failed (key ``controller.name``).
        GainError: an unknown gain or option of a built-in controller.
        ControllerError: a user's controller whose constructor raised (any error,
            ``SystemExit`` included), or that is not a Controller.
    """
    try:
        factory, source = locate_controller(name, base_dir, allow_outside=allow_outside)
    except ControllerError as e:
        raise ScenarioError("controller.name", str(e)) from None
    if name in CONTROLLERS:
        ctrl = factory(gains=dict(gains or {}), options=dict(options or {}))
    else:
        try:
            ctrl = factory(gains=dict(gains or {}), options=dict(options or {}))
        except KeyboardInterrupt:
            raise
        except TypeError as e:
            if e.__traceback__ is not None and e.__traceback__.tb_next is None:
                # raised at the call itself: the signature does not take gains and options
                raise ControllerError(f"controller {name!r} must accept the keyword arguments "
                                      f"gains and options (dicts): {e}") from e
            raise ControllerError(f"controller {name!r}: constructing it failed: "
                                  f"{_cause(e)}") from e
        except BaseException as e:  # any error of the user's constructor, sys.exit() too
            raise ControllerError(f"controller {name!r}: constructing it failed: "
                                  f"{_cause(e)}") from e
    if not isinstance(ctrl, Controller):
        raise ControllerError(f"controller {name!r} built a {type(ctrl).__name__}, not a "
                              "mobman_pin.control.interface.Controller")
    if source.kind != "built-in":
        try:
            ctrl._mobman_source = source  # type: ignore[attr-defined]
        except (AttributeError, TypeError):  # __slots__: the source is not recorded
            pass
    return ctrl


def controller_for_scenario(name: str | None, scenario) -> Controller:
    """Controller ``name`` (default: the scenario's) for a scenario.

    The scenario's gains and options are written for its own controller; they are passed to
    controllers of the same family (the robust law and its variants share gain names and
    meanings). A controller of another family (e.g. "pd" for a "robust" scenario) gets its own
    defaults, so that a shared name such as K_p is not silently reinterpreted. A controller
    file is found relative to the scenario's folder and must lie inside it unless the
    scenario sets ``[controller] allow_outside = true``.
    """
    own = scenario.controller.name
    name = name or own
    base = Path(scenario.path).parent if getattr(scenario, "path", None) else None
    outside = bool(getattr(scenario.controller, "allow_outside", False))
    same = name == own or (name in FAMILY and FAMILY.get(name) == FAMILY.get(own))
    if not same:
        return make_controller(name, base_dir=base, allow_outside=outside)
    return make_controller(name, scenario.controller.gains, scenario.controller.options,
                           base_dir=base, allow_outside=outside)

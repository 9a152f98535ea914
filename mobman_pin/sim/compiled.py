"""The compiled engine: the whole closed loop of :func:`mobman_pin.sim.loop.simulate` in C++.

:func:`simulate_compiled` takes simulate()'s arguments and returns the same
:class:`~mobman_pin.sim.loop.SimulationResult` (signals with the same names, shapes and units,
:mod:`mobman_pin.sim.signals`; ``info["engine"] == "compiled"``). The C++
(``mobman_pin._core.ClosedLoop``, src/mobman/) mirrors the Python engine operation by operation,
so both agree to round-off (tests/test_engines.py: 1e-9 of each signal's scale).

What it runs (:func:`unsupported_reason` names anything else, and ``engine = "auto"`` then runs
the python engine with an :class:`~mobman_pin.exceptions.EngineFallbackWarning`):

* the plant: a :class:`~mobman_pin.plant.plant.Plant` (not a subclass) on a
  :class:`~mobman_pin.model.projections.ConstrainedModel` with the partition null space,
  :class:`~mobman_pin.model.constraints.WheelRolling` wheels and at least one
  :class:`~mobman_pin.model.constraints.PlaneContact`; any disturbance callable (tabulated at
  every step time t_k and t_k + dt_sim); the sensor models (plant/sensors.py, in C++ in
  src/mobman/sensors.hpp, their noise drawn here from each channel's seeded stream) and the
  contact model (plant/contact.py: unilateral contact, impacts, Coulomb and viscous friction;
  src/mobman/contact.hpp);
* **any controller** (:func:`controller_reason`): a composition of the shipped laws (a
  :class:`~mobman_pin.controllers.HybridController` of a shipped motion law, force law,
  :class:`CurrentDrive` and :class:`DeltaSchedule` or none) runs entirely in C++ whatever its
  classes are called, provided they override none of the shipped classes' methods; any other
  controller (a user's :class:`~mobman_pin.control.Controller`, a subclass that overrides
  ``update``) has its ``update`` called from the C++ loop at every control instant
  (:class:`CompiledRun`), with a :class:`CompiledTermsModel` as its nominal model (the terms
  from C++); the current loop it returns runs in C++ when it is a shipped one
  (VoltageOutput, PICurrentLoop, RobustCurrentLoop, or a subclass overriding none of their
  methods), else in Python at every step;
* any reference callable (tabulated at the control instants; a tabulated
  :class:`~mobman_pin.scenarios.runner.ScenarioReference` is read from its table);
* the integrators "heun", "euler" and "ab2", with the projection on (``project=True``).

The nominal model's terms for the shipped laws are computed with the products the laws use
(Cbar zeta_dot + G1 as H^T (M drift + nle), no Coriolis matrix) when the controller measures
the true state; when the nominal model has the plant's Pinocchio model and constraints (the
shipped scenarios: only the motors' parameters differ) and no contact model switches the
plant's step, the controller reads the plant's Pinocchio results at the measured state instead
of computing them again. With encoders or velocity sensors the measured state is off the
constraint manifolds, where those products differ from ModelTerms', so every term is computed
at the measured state (what the python engine's laws read).
"""

from __future__ import annotations

import dataclasses
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from mobman_pin.control import Measurement, check_command
from mobman_pin.control.current_loops import (
    PICurrentLoop,
    RobustCurrentLoop,
    VoltageOutput,
    shipped_loop,
)
from mobman_pin.control.interface import controller_name, plain_parameters
from mobman_pin.defaults import (
    DEFAULT_INTEGRATOR,
    DT_CONTROL,
    DT_SIM,
    INTEGRATORS,
    LOG_EVERY,
    RESIDUAL_BOUND,
)
from mobman_pin.exceptions import (
    ControllerError,
    ControllerFaultError,
    CurrentLoopError,
    SimulationDivergedError,
    SimulationSetupError,
)
from mobman_pin.model.projections import ConstrainedModel, ModelTerms, check_state
from mobman_pin.sim import _engine
from mobman_pin.sim.faults import (
    acknowledge_interrupt,
    controller_fault,
    controller_label,
    interrupt_pending,
    measurement_signal,
    reset_controller,
    timed_call,
    timed_update,
)
from mobman_pin.sim.signals import (
    REALISM_LOGGED,
    SIGNAL_UNITS,
    allocate_logs,
    energy_dict,
    figures_dict,
    loop_diagnostics,
    mechanics_ledger,
)

__all__ = ["CHUNK", "INTEGRATORS", "CompiledRun", "CompiledTermsModel", "compiled_controller",
           "controller_reason", "overrides", "prepare", "realism_reason", "simulate_compiled",
           "unsupported_reason"]

#: the integrators of the compiled engine
#: steps per call into C++ between progress-bar updates
CHUNK = 4000


def _laws():
    from mobman_pin.controllers import HybridController
    from mobman_pin.controllers import laws as L

    motion = {L.PassivityMotionLaw: "passivity", L.RobustMotionLaw: "robust",
              L.ComputedTorqueMotionLaw: "computed_torque", L.PDMotionLaw: "pd"}
    force = {L.NominalForceLaw: "nominal", L.PrintedForceLaw: "printed",
             L.BoundaryLayerForceLaw: "boundary_layer"}
    return HybridController, L, motion, force


def overrides(cls: type, base: type) -> list[str]:
    """The methods (non-dunder callables and properties) ``cls`` defines over ``base``.

    Empty when ``cls`` is ``base`` or a subclass that only renames it or sets attributes (its
    own ``__init__`` included): such a class behaves as ``base`` does.
    """
    out = []
    for klass in cls.__mro__:
        if klass is base:
            break
        for name, val in vars(klass).items():
            if name.startswith("__") and name.endswith("__"):
                continue
            if callable(val) or isinstance(val, (property, classmethod, staticmethod)):
                out.append(f"{klass.__qualname__}.{name}")
    return out


def _shipped(obj, classes) -> type | None:
    """The shipped class among ``classes`` that ``obj`` behaves as, or None.

    That is the nearest of ``classes`` in its type's method resolution order, provided the type
    overrides none of its methods.
    """
    cls = type(obj)
    key = (cls, tuple(classes))
    if key in _SHIPPED:
        return _SHIPPED[key]
    found = None
    for klass in cls.__mro__:
        if klass in classes:
            found = None if overrides(cls, klass) else klass
            break
    if len(_SHIPPED) < 4096:
        _SHIPPED[key] = found
    return found


#: (type, classes) -> what _shipped found (a class's methods do not change during a run)
_SHIPPED: dict[tuple, type | None] = {}


def _name(obj) -> str:
    cls = type(obj)
    return (cls.__qualname__ if cls.__module__.startswith("mobman_pin.") else
            f"{cls.__module__}.{cls.__qualname__}")


def controller_reason(controller) -> str | None:
    """Why the compiled engine runs this controller's ``update`` in Python, or None.

    None: the controller is a composition of the shipped laws (a
    :class:`~mobman_pin.controllers.HybridController` of a shipped motion law, force law,
    :class:`CurrentDrive` and :class:`DeltaSchedule` or none), whatever its classes are
    called: a subclass that overrides none of their methods (it may rename them, set
    attributes or have its own ``__init__``) runs entirely in C++. Otherwise (any other
    :class:`~mobman_pin.control.Controller`, or a subclass that overrides a method) the
    compiled loop calls the controller's ``update`` at every control instant (see
    :class:`CompiledRun`); the string says why.
    """
    HybridController, L, motion, force = _laws()
    if not isinstance(controller, HybridController):
        return f"controller {_name(controller)} is not a HybridController of the shipped laws"
    over = overrides(type(controller), HybridController)
    if over:
        return f"controller {_name(controller)} overrides {', '.join(over)}"
    parts = (("motion law", controller.motion, motion), ("force law", controller.force, force),
             ("drive", controller.drive, (L.CurrentDrive,)))
    for role, part, classes in parts:
        if _shipped(part, classes) is None:
            return f"its {role} {_name(part)} is not a shipped law (or overrides one's methods)"
    s = controller.schedule
    if s is not None and _shipped(s, (L.DeltaSchedule,)) is None:
        return f"its schedule {_name(s)} is not DeltaSchedule (or overrides its methods)"
    return None


def unsupported_reason(plant, controller, nominal, *, project: bool = True,
                       integrator: str = DEFAULT_INTEGRATOR) -> str | None:
    """Why the compiled engine cannot run this closed loop, or None when it can.

    Checks the extension (:func:`mobman_pin.sim._engine.unavailable_reason`), the plant, the nominal
    model, ``project`` and ``integrator`` (see the module docstring). Any controller runs: a
    composition of the shipped laws in C++, any other one called from the loop
    (:func:`controller_reason`).
    """
    from mobman_pin.plant.plant import Plant

    why = _engine.unavailable_reason()
    if why is not None:
        return why
    if type(plant) is not Plant:
        return f"plant {type(plant).__name__} (compiled: Plant)"
    for role, model in (("plant", plant.model), ("nominal model", nominal.model)):
        why = _engine.unsupported_reason(model)
        if why is not None:
            return f"the {role}'s {why}"
    if plant.model.k < 1:
        return "no holonomic contact (compiled: at least one PlaneContact)"
    why = realism_reason(plant)
    if why is not None:
        return why
    if not project:
        return "project=False (compiled: the velocity projection on)"
    if integrator not in INTEGRATORS:
        return f"integrator {integrator!r} (compiled: {', '.join(INTEGRATORS)})"
    return None


def realism_reason(plant) -> str | None:
    """The plant's sensor or contact models that the compiled engine cannot run, or None.

    Both engines implement every sensor model (plant/sensors.py; src/mobman/sensors.hpp) and
    the contact model (plant/contact.py; src/mobman/contact.hpp); the contact model needs
    exactly one :class:`~mobman_pin.model.constraints.PlaneContact` on either engine.
    """
    contact = getattr(plant, "contact", None)
    model = getattr(plant, "model", None)
    if contact is not None and not contact.ideal and model is not None:
        if model.k != 1 or not hasattr(model.contacts[0], "normal"):
            return f"{contact.describe()} on {model.k} contacts (the contact model needs one PlaneContact)"
    return None


def _sensor_setup(plant, dt_control: float, n_ctrl: int) -> tuple[dict, dict] | None:
    """set_sensors' spec and noise tables for the plant's sensors, or None without sensors.

    The noise is drawn as :class:`~mobman_pin.plant.sensors.SensorSuite` draws it: channel i
    from ``default_rng(SeedSequence(seed, spawn_key=(i,)))``, one standard-normal row per
    control instant (``standard_normal((N, size))`` gives the rows that N calls of
    ``standard_normal(size)`` give). The encoders' steps and the odometry's map are those the
    python engine uses (:func:`~mobman_pin.plant.sensors.sensor_layout`,
    :func:`~mobman_pin.plant.sensors.encoder_noise_and_steps`); the pose's source is
    ``spec["pose"]`` ("truth", "odometry", "external"), its noise stream spawn_key 4.
    """
    from mobman_pin.plant.sensors import encoder_noise_and_steps, first_order_beta, sensor_layout

    sp = plant.sensors
    if sp is None or not sp.channels():
        return None
    model = plant.model
    n, m, k = model.n, plant.motors.n_motors, model.k

    def rng(i: int):
        return np.random.default_rng(np.random.SeedSequence(int(plant.seed), spawn_key=(i,)))

    spec: dict = {"dt_control": float(dt_control), "encoders": sp.encoders is not None,
                  "velocity": sp.velocity is not None, "force": sp.force is not None,
                  "current": sp.current is not None}
    noise: dict = {"enc": None, "vel": None, "force": None, "cur": None, "pose": None,
                   "n_rows": n_ctrl}
    layout = sensor_layout(plant)
    source = sp.pose_source()
    spec["pose"] = source
    if source != "truth":
        if layout.base is None or (source == "odometry" and layout.odometry is None):
            raise ValueError(f"sensors: a pose from {source} needs a planar base with two wheels")
        spec["pose_base"] = [int(i) for i in layout.base]
        if source == "odometry":
            assert layout.wheels is not None and layout.odometry is not None
            spec["pose_wheels"] = [int(i) for i in layout.wheels]
            spec["pose_odometry"] = [float(x) for x in np.asarray(layout.odometry).ravel()]
        else:
            p = sp.pose
            assert p is not None
            spec.update(pose_std_xy=float(p.noise_std_xy), pose_std_theta=float(p.noise_std_theta))
            if p.noise_std_xy > 0 or p.noise_std_theta > 0:
                noise["pose"] = rng(4).standard_normal((n_ctrl, 3))
    e = sp.encoders
    if e is not None:
        std, step = encoder_noise_and_steps(e, layout)
        spec.update(enc_std=std, enc_step=step.astype(float), enc_noise=bool(np.any(std > 0)),
                    enc_quant=bool(np.any(step > 0)), enc_delay=int(e.delay))
        if spec["enc_noise"]:
            noise["enc"] = rng(0).standard_normal((n_ctrl, n))
    vs = sp.velocity
    if vs is not None:
        spec.update(vel_differentiated=vs.kind == "differentiated", vel_std=float(vs.noise_std),
                    vel_beta=first_order_beta(vs.cutoff_hz, dt_control), vel_delay=int(vs.delay))
        if vs.kind == "measured" and vs.noise_std > 0:
            noise["vel"] = rng(1).standard_normal((n_ctrl, n))
    f = sp.force
    if f is not None:
        spec.update(f_std=float(f.noise_std), f_bias=float(f.bias),
                    f_beta=first_order_beta(f.bandwidth_hz, dt_control),
                    f_sat=float(f.saturation), f_delay=int(f.delay))
        if f.noise_std > 0:
            noise["force"] = rng(2).standard_normal((n_ctrl, k))
    c = sp.current
    if c is not None:
        spec.update(c_std=float(c.noise_std), c_res=float(c.resolution), c_delay=int(c.delay))
        if c.noise_std > 0:
            noise["cur"] = rng(3).standard_normal((n_ctrl, m))
    return spec, noise


def compiled_controller(controller, nominal) -> dict:
    """The controller's description for ``_core.ClosedLoop`` (after ``controller.reset``)."""
    _, L, motion, force = _laws()
    m, f, d, s = controller.motion, controller.force, controller.drive, controller.schedule
    vec = lambda x: np.atleast_1d(np.asarray(x, float)).ravel()  # noqa: E731
    g: dict[str, object] = {}
    kind_m = motion[_shipped(m, motion)]
    if kind_m in ("passivity", "robust"):
        g.update(K_p=vec(m.K_p), k_zeta=vec(m.k_zeta), K_i=vec(m.K_i))
        if kind_m == "robust":
            g.update(c=vec(m.c), W=vec(m.W), rho=float(m.rho))
    elif kind_m == "computed_torque":
        g.update(K_pp=vec(m.K_pp), K_v=vec(m.K_v))
    else:
        g.update(K_p=vec(m.K_p), K_v=vec(m.K_v))
    kind_f = force[_shipped(f, force)]
    g["K_f"] = vec(f.K_f)
    if kind_f in ("nominal", "boundary_layer"):
        g["K_fI"] = vec(f.K_fI)
    if kind_f == "boundary_layer":
        g.update(chi=vec(f.chi), kappa_f=float(f.kappa_f))
    if kind_f == "printed":
        g["c_force"] = vec(f.c)
    g.update(K_d=vec(d.K_d), tau_filter=float(d.tau_filter), alpha=vec(d.alpha),
             K_iI=vec(d.K_iI))
    if s is not None:
        g.update(delta_a=float(s.delta_a), delta_b=float(s.delta_b), delta_c=float(s.delta_c))
    mot = d.motors
    return {"motion": kind_m, "force": kind_f, "drive": d.loop, "schedule": s is not None,
            "gains": g,
            "motors": {**{k: vec(getattr(mot, k)) for k in ("L_a", "R_a", "K_e", "K_N", "G_r")},
                       # the anti-windup's supply (HybridController.update): empty for none
                       "v_max": (np.zeros(0) if nominal.motors.v_max is None
                                 else vec(nominal.motors.v_max))},
            "motor_q_index": [int(i) for i in d.motor_index],
            "zeta_q_index": [int(i) for i in nominal.model.zeta_indices]}


def _controller_label(controller) -> str:
    """check_command's name of the controller ("controller 'robust'")."""
    return controller_name(controller)


def _reference_table(reference: Callable, times: np.ndarray, nz: int, k: int):
    """zeta, zeta_dot, zeta_ddot (N, nz) and lambda_d (N, k) at the control instants ``times``.

    These are the rows simulate() would read: a reference's vectorized ``table(times, k)`` when
    it has one, as :class:`~mobman_pin.scenarios.runner.ScenarioReference` does, else calls.
    """
    table = getattr(reference, "table", None)
    if callable(table):
        return table(times, k)
    N = times.size
    z = np.empty((N, nz))
    zd = np.empty((N, nz))
    zdd = np.empty((N, nz))
    lam = np.empty((N, k))
    for j, t in enumerate(times.tolist()):
        r = reference(t)
        z[j], zd[j], zdd[j], lam[j] = r.zeta, r.zeta_dot, r.zeta_ddot, r.lambda_d
    return z, zd, zdd, lam


def _disturbance_tables(disturbance, t: np.ndarray, t_next: np.ndarray, n: int):
    """(index, d at t, d at t_next) of a disturbance callable; index [] for none."""
    if disturbance is None:
        return [], None, None
    table = getattr(disturbance, "table", None)
    if callable(table):  # a scenario's disturbance: vectorized (runner.ScenarioDisturbance)
        d0 = table(t)
        # d at t_next[i] is d0[i + 1] wherever t_next[i] == t[i + 1] to the bit (most rows):
        # evaluate only the other rows (the same arithmetic, half the sines)
        d1 = np.empty_like(d0)
        same = np.zeros(t.size, dtype=bool)
        same[:-1] = t_next[:-1] == t[1:]
        d1[:-1][same[:-1]] = d0[1:][same[:-1]]
        other = ~same
        if other.any():
            d1[other] = table(t_next[other])
        return list(disturbance.index), d0, d1
    d0 = np.empty((t.size, n))
    d1 = np.empty((t.size, n))
    for i, (a, b) in enumerate(zip(t.tolist(), t_next.tolist(), strict=True)):
        d0[i] = disturbance(a)
        d1[i] = disturbance(b)
    return list(range(n)), d0, d1


def _same_kwargs(ka: dict, kb: dict) -> bool:
    """Whether two compiled models' arguments describe the same Pinocchio model and constraints.

    The arguments are those of :func:`_engine.compiled_model_kwargs`.
    """
    if ka is kb:
        return True
    if ka.keys() != kb.keys():
        return False
    for key in ka:
        x, y = ka[key], kb[key]
        if key == "contacts":
            if len(x) != len(y) or any(
                    (c.frame_id, c.offset) != (e.frame_id, e.offset)
                    or not np.array_equal(c.point, e.point)
                    or not np.array_equal(c.normal, e.normal) for c, e in zip(x, y, strict=True)):
                return False
        elif isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            if not np.array_equal(x, y):
                return False
        elif x != y:
            return False
    return True


class _BufferView:
    """A PackedTerms field that ModelTerms defines on the class (M_L, C_L, G_L): its view."""

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name

    def __get__(self, obj: PackedTerms | None, owner: type | None = None):
        if obj is None:
            return self
        return obj.__getattr__(self.name)


class PackedTerms(ModelTerms):
    """:class:`~mobman_pin.model.projections.ModelTerms` read from one packed copy of C++ terms.

    ``_core.ConstrainedModel.evaluate_into`` copies every term into one new array (made
    read-only); each field is a read-only view into it, made when first read (a controller
    pays only for the terms it reads). The buffer belongs to this object alone: a later evaluation never
    overwrites it, so terms kept from an earlier step keep their values. Built by
    :meth:`CompiledTermsModel.evaluate`; ``dataclasses.replace`` gives a plain copy.
    """

    def __getattr__(self, name: str) -> np.ndarray:
        d = self.__dict__
        layout = d.get("layout_")
        if layout is None or name not in layout:
            raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")
        off, end, shape = layout[name]
        a = d["buffer_"][off:end]  # a read-only view (the buffer is read-only)
        if len(shape) == 2:
            a = a.reshape(shape)  # row-major in the buffer
        d[name] = a
        return a

    # ModelTerms computes these when first read; here they are views like the others (a
    # non-data descriptor: once read, the instance's own entry is found first)
    M_L = _BufferView()
    C_L = _BufferView()
    G_L = _BufferView()


def _terms_layout(n: int, l_: int, k: int, p: int, m: int) -> tuple[dict, int]:
    """Where each term sits in evaluate_into's buffer: name -> (start, end, shape); its size."""
    nz = p - k
    shapes = {"q": (n,), "v": (n,), "M": (n, n), "C": (n, n), "G": (n,), "A": (l_, n),
              "Adot": (l_, n), "h": (k,), "J": (k, n), "Jdot": (k, n), "H": (n, p),
              "Hdot": (n, p), "J1": (k, p), "J1dot": (k, p), "L": (p, nz), "Ldot": (p, nz),
              "M1": (p, p), "C1": (p, p), "G1": (p,), "B1": (p, m), "Cbar": (p, nz),
              "Z": (k, p), "eta_dot": (p,), "zeta_dot": (nz,), "M_L": (nz, nz),
              "C_L": (nz, nz), "G_L": (nz,)}
    assert list(shapes)[:_N_FIELDS] == _TERM_FIELDS
    out, off = {}, 0
    for name, shape in shapes.items():
        size = int(np.prod(shape))
        out[name] = (off, off + size, shape)
        off += size
    return out, off


class CompiledTermsModel(ConstrainedModel):
    """A nominal :class:`~mobman_pin.model.projections.ConstrainedModel` whose terms come from C++.

    What a Python controller on the compiled engine gets as ``nominal.model``: the same object
    in every respect (it shares the wrapped model's attributes: robot, partition, contacts,
    ``state``, ``kkt_step``...), except that :meth:`evaluate` computes the
    :class:`~mobman_pin.model.projections.ModelTerms` in C++ (``_core.ConstrainedModel``: every
    term, M_L, C_L and G_L included) and hands them over as :class:`PackedTerms` (one copy,
    read-only views), so that the controller pays for its own arithmetic.
    tests/test_compiled_model.py checks the C++ terms against the Python ones to 1e-12.

    It is live: a change made through :meth:`set_body_inertia` or :meth:`set_armature` (they
    count in ``revision``) is copied into the C++ model before the next evaluation.

    Args:
        model: the nominal model.
        core: its ``_core.ConstrainedModel`` (:func:`mobman_pin.sim._engine.compiled_model_kwargs`).
    """

    def __init__(self, model: ConstrainedModel, core):  # noqa: D107 - documented above
        self.__dict__.update(model.__dict__)  # not ConstrainedModel.__init__: the same model
        self.core_terms = core
        self.wrapped = model
        self.synced_revision = self.revision
        self._layout, size = _terms_layout(self.n, self.l, self.k, self.p, self.B.shape[1])
        self._size = size
        self._names = tuple(self.robot.joint_names)
        self._into = core.evaluate_into
        # the buffer of the last terms handed out: written again only when nothing holds it
        self._last = _readonly_buffer(size)

    def _sync(self) -> None:
        """The Python model's inertias and armature into the C++ model."""
        model = self.model
        params = np.array([model.inertias[j].toDynamicParameters()
                           for j in range(1, model.njoints)], dtype=float).T
        self.core_terms.set_dynamic_parameters(np.ascontiguousarray(params),
                                               np.asarray(model.armature, float))
        self.synced_revision = self.revision

    def evaluate(self, q: np.ndarray, v: np.ndarray) -> ModelTerms:
        """All terms at (q [m, rad], v [m/s, rad/s]), computed in C++ (see the class).

        Raises:
            TypeError, ValueError: as :meth:`ConstrainedModel.evaluate
                <mobman_pin.model.projections.ConstrainedModel.evaluate>` (the same check and
                message, :func:`~mobman_pin.model.projections.check_state`).
            SingularPartitionError: a partition block is singular at q.
        """
        if self.revision != self.synced_revision:
            self._sync()
        buf = self._last
        if _refcount(buf) > 3:  # the last terms (or a view of them) are still held: a new one
            buf = self._last = _readonly_buffer(self._size)
        try:
            self._into(q, v, buf)
        except TypeError:  # not C-contiguous float64 arrays: checked, converted, again
            check_state(q, v, self.n, self._names)  # refuses what is not real numbers
            self._into(np.ascontiguousarray(q, float), np.ascontiguousarray(v, float), buf)
        except ValueError:  # C++ refused a size or a non-finite entry
            check_state(q, v, self.n, self._names)  # the python engine's message
            raise
        terms = _new_object(PackedTerms)
        d = terms.__dict__
        d["buffer_"] = buf
        d["layout_"] = self._layout
        return terms


def _mirror(model: ConstrainedModel) -> ConstrainedModel:
    """NominalModel.replace_model's mirror: the model with its terms from C++ when it can."""
    if _engine.unsupported_reason(model) is not None:
        return model  # the python model's own evaluate (slower, the same terms)
    core = _engine.load_core()
    assert core is not None
    return CompiledTermsModel(model, core.ConstrainedModel(**_engine.compiled_model_kwargs(model)))


_TERM_FIELDS = [f.name for f in dataclasses.fields(ModelTerms)]
_N_FIELDS = len(_TERM_FIELDS)
_new_object = object.__new__
_empty = np.empty
_refcount = sys.getrefcount


def _readonly_buffer(size: int) -> np.ndarray:
    """A new read-only float64 buffer for the C++ side to write into (see evaluate_into)."""
    buf = np.empty(size)
    buf.setflags(write=False)
    return buf


def _shipped_loop(cmd) -> tuple | None:
    """set_command's arguments for a shipped current loop, or None for a loop of one's own.

    A subclass of a shipped loop that overrides none of its methods counts as the shipped one.
    """
    cls = shipped_loop(cmd)
    if cls is None:
        return None
    d = cmd.__dict__
    vec = _vec
    if cls is VoltageOutput:
        return ("voltage", vec(d["v_ff"]), _EMPTY, _EMPTY, _EMPTY, _EMPTY, _EMPTY, 1.0)
    if cls is PICurrentLoop:
        return ("pi", vec(d["v_ff"]), vec(d["I_ref"]), vec(d["K_p"]), vec(d["K_i"]),
                vec(d["z"]), _EMPTY, 1.0)
    mu = vec(d["mu"])
    if mu.size > 3:  # the compiled loop holds at most 3 bounds
        return None
    return ("robust", vec(d["v_ff"]), vec(d["I_ref"]), vec(d["K_d"]), _EMPTY, _EMPTY, mu,
            float(d["delta"]))


def _loop_args(kind: type, params: dict, scalars: list[np.ndarray]) -> tuple | None:
    """set_command's arguments from a shipped loop's plain parameters (plain_parameters).

    A float goes in one of ``scalars`` (one-value arrays set_command copies at once); None for
    a robust loop with more than 3 bounds (the compiled loop holds 3: it runs in Python).
    """
    vals = []
    for i, x in enumerate(params.values()):
        if type(x) is float or type(x) is int:
            a = scalars[i]
            a[0] = x
            x = a
        vals.append(x)
    if kind is VoltageOutput:
        return ("voltage", vals[0], _EMPTY, _EMPTY, _EMPTY, _EMPTY, _EMPTY, 1.0)
    if kind is PICurrentLoop:
        return ("pi", vals[0], vals[1], vals[2], vals[3], vals[4], _EMPTY, 1.0)
    if vals[3].size > 3:
        return None
    return ("robust", vals[0], vals[1], vals[2], _EMPTY, _EMPTY, vals[3], float(vals[4][0]))


_EMPTY = np.zeros(0)


def _vec(x) -> np.ndarray:
    """A value as a 1-D float64 array (a scalar: one value, which set_command gives every motor)."""
    if type(x) is np.ndarray and x.ndim == 1 and x.dtype.char == "d":
        return x
    if type(x) is float:
        return np.array((x,))
    a = np.asarray(x, dtype=float)
    return a if a.ndim == 1 else a.reshape(-1)


class CompiledRun:
    """A prepared compiled run: the ``_core.ClosedLoop`` with its tables and log arrays.

    Built by :func:`prepare`; :meth:`advance` runs steps (without the GIL), :meth:`result`
    gives the :class:`~mobman_pin.sim.loop.SimulationResult`. :func:`simulate_compiled` is
    prepare + advance to the end + result.

    With a Python controller (:func:`controller_reason` not None) the C++ loop stops at every
    control instant after the plant's step; :meth:`advance` then builds the
    :class:`~mobman_pin.control.Measurement` (copies: the controller may keep them) and the
    :class:`~mobman_pin.control.Reference` (``reference(t)``), calls ``controller.update``,
    checks its command (:func:`~mobman_pin.control.check_command`) and hands a shipped current
    loop to C++ (its state, a PI loop's integral, is written back into the Python object
    before the next update); a loop of the controller's own runs in Python at every step
    (:meth:`Plant.electrical_advance`, its ``implicit_step`` at every electrical substep) while
    the rest of the step stays in C++. The loop's diagnostics are taken at the update.
    """

    def __init__(self, sim, logs: dict, info: dict, duration: float, *, plant=None,
                 controller=None, reference=None, dt_sim: float = DT_SIM,
                 control_every: int = 1, external: bool = False,
                 update_limit_s: float | None = None, reset_fault=None, timer=None,
                 pause: bool = False):
        self.sim, self.logs, self.info, self.duration = sim, logs, info, duration
        self.pause = pause
        self.plant, self.controller, self.reference = plant, controller, reference
        self.dt_sim, self.control_every, self.external = dt_sim, control_every, external
        self.log_every = int(info.get("log_every", 1))
        self.reset_fault = reset_fault
        self.cmd: object = None  # the command in force (a shipped loop, or _OwnLoop)
        self._writes_back = False
        self._scalars = [np.zeros(1) for _ in range(5)]  # _loop_args' one-value arrays
        self._last_cmd: object = None
        self._diag: list[list[tuple[str, np.ndarray]] | None] = []
        self._diag_sizes: dict[str, int] = {}
        from mobman_pin.sim.faults import UpdateTimer

        self.timer = timer if timer is not None else UpdateTimer(update_limit_s)
        if plant is not None:
            n, m, k = plant.model.n, plant.motors.n_motors, plant.model.k
            # measurement_into's buffer: q, v, I, lambda_h (measured), then the true currents
            self._meas_layout = {"q": (0, n), "v": (n, 2 * n), "I": (2 * n, 2 * n + m),
                                 "lambda_h": (2 * n + m, 2 * n + m + k)}
            self._I_true = 2 * n + m + k
            self._meas_size = 2 * n + 2 * m + k
            self._meas_buf = _readonly_buffer(self._meas_size)
            self._n_motors = m
            l_ = plant.model.l
            # instant_into's buffer: lambda_h (true), h, A v, J v
            self._inst_layout = {"lambda_h": (0, k), "h": (k, 2 * k), "Av": (2 * k, 2 * k + l_),
                                 "Jv": (2 * k + l_, 3 * k + l_)}
            self._inst_size = 3 * k + l_

    @property
    def done(self) -> bool:
        """Whether the run has ended (its last step, or a fault)."""
        return bool(self.sim.done)

    def advance(self, steps: int) -> None:
        """Run up to ``steps`` more integration steps (fewer at the end or on a fault).

        Raises:
            ControllerFaultError: a Python controller's own code raised (its update, its
                current loop) or an update passed ``update_limit_s``.
        """
        sim = self.sim
        end = sim.step + int(steps)
        while True:
            sim.advance(end)
            w = sim.waiting
            if w == 0:
                return
            if w == 1:
                if self.pause:
                    return  # at a control instant: command() goes on
                self._command()
            else:
                self._electrics()

    @property
    def waiting(self) -> bool:
        """Whether the run waits at a control instant for :meth:`command` (``pause``)."""
        return self.sim.waiting == 1

    def write_back(self) -> None:
        """The state the C++ loop advanced, back into the last command's Python object.

        A PI loop's integral z, a robust loop's warm start: before the next command (and
        before a caller reads the loop it gave).
        """
        prev = self.cmd
        if self._writes_back and isinstance(prev, (PICurrentLoop, RobustCurrentLoop)):
            # (a PI loop without an integral keeps its z, the C++ loop does not advance it)
            z, s_prev = self.sim.loop_state
            if isinstance(prev, PICurrentLoop):
                prev.z = z
            else:
                prev.s_prev = None if s_prev < 0 else float(s_prev)
            self._writes_back = False

    def measurement(self) -> tuple[Measurement, np.ndarray]:
        """(What the controller measures now (read-only copies), the true currents (m,) [A]).

        At a control instant (the run waiting for its command).
        """
        buf = self._meas_buf  # the last measurement's, when nothing holds it any more
        if _refcount(buf) > 3:
            buf = self._meas_buf = _readonly_buffer(self._meas_size)
        self.sim.measurement_into(buf)
        return Measurement.packed(float(self.sim.time), buf, self._meas_layout), buf[self._I_true:]

    def instant(self) -> dict[str, np.ndarray]:
        """The present step's true lambda_h (k,) [N], h (k,) [m], Av (l,), Jv (k,) [m/s]."""
        buf = np.empty(self._inst_size)
        self.sim.instant_into(buf)
        return {name: buf[a:b] for name, (a, b) in self._inst_layout.items()}

    def command(self, cmd=None, *, external: object = None) -> None:
        """The command of the control period starting now (the run :attr:`waiting`).

        Args:
            cmd: None for the run's own controller (a Python controller's ``update``, or the
                compiled controller in C++); else a
                :class:`~mobman_pin.control.CurrentLoop` from the caller, checked with
                :func:`~mobman_pin.control.check_command` (a
                :class:`~mobman_pin.exceptions.ControllerError` naming ``external``).
            external: who gave ``cmd`` (named in check_command's message).
        """
        if self.sim.waiting != 1:
            raise SimulationSetupError("CompiledRun.command: the run is not at a control instant")
        if cmd is None:
            if self.external:
                self._command()
            else:
                self.write_back()
                self.sim.use_controller()
                self.cmd = None
            return
        self.write_back()
        if type(cmd) is PICurrentLoop and not self.external and self._pi_fast(cmd):
            return
        who = external if external is not None else self.controller
        I = None  # the true currents, read only where the check needs them
        plain = plain_parameters(cmd, self._n_motors)
        if plain is not None:
            args = _loop_args(*plain, self._scalars)
        else:
            _, I = self.measurement()
            cmd = check_command(cmd, I, who, voltage=False)
            args = _shipped_loop(cmd)
            if args is None:
                check_command(cmd, I, who)
        if self.external:  # the diagnostics list has one entry per control instant
            k = int(self.sim.step)
            logged = (k + (-k) % self.log_every) < k + self.control_every
            self._diag.append(loop_diagnostics(cmd, who, float(self.sim.time)) if logged else None)
        self._last_cmd = cmd
        self._apply(cmd, args, I, who)

    def _pi_fast(self, cmd: PICurrentLoop) -> bool:
        """A PICurrentLoop of float64 vectors or numbers handed to C++ at once; False: not so.

        Its sizes are checked in C++ (m values or one) and its voltages at the present currents
        must be finite, which any NaN or infinite parameter makes them not; for anything else
        the caller takes check_command's path (and its message).
        """
        d = cmd.__dict__
        args: list[np.ndarray] = []
        for key in ("v_ff", "I_ref", "K_p", "K_i", "z"):
            x: Any = d.get(key)
            kind = type(x)
            if kind is np.ndarray:
                if x.dtype.char != "d" or x.ndim != 1:
                    return False
            elif kind is float or kind is int:
                x = np.array((x,), float)
            else:
                return False
            args.append(x)
        try:
            ok = self.sim.set_command("pi", *args, _EMPTY, 1.0, "PICurrentLoop")
        except ValueError:  # a size C++ refused
            return False
        if not ok:
            return False
        self._last_cmd = self.cmd = cmd
        self._writes_back = any(args[3].tolist())  # an integral to write back before the next
        return True

    def set_state(self, q: np.ndarray, v: np.ndarray, I: np.ndarray) -> None:
        """Replace q, v (n,) and I (m,) at the present control instant (the run waiting).

        Step k is taken again from its start (the plant's step, the measurement) and the run
        waits at this instant again.
        """
        c = np.ascontiguousarray
        self.sim.set_state(c(q, float), c(v, float), c(I, float))
        self.advance(1)

    def _command(self) -> None:
        if interrupt_pending():  # a Ctrl-C that an import or a library swallowed
            raise KeyboardInterrupt
        sim, controller = self.sim, self.controller
        self.write_back()
        t = float(sim.time)
        meas, I = self.measurement()
        ref = self.reference(t)
        timer = self.timer
        try:
            cmd = timed_update(controller, meas, ref, timer)
            # the one check of both engines (check_command; a shipped loop's voltages are
            # computed and checked in C++): its fast path, else the whole check
            plain = plain_parameters(cmd, I.size)
            if plain is not None:
                args = _loop_args(*plain, self._scalars)
            else:
                cmd = check_command(cmd, I, controller, voltage=False)
                args = _shipped_loop(cmd)
            if args is None:  # a loop of its own: its voltage(I) in Python (its code: timed)
                timed_call(timer, "voltage", check_command, cmd, I, controller)
            # the diagnostics of the updates whose period holds a logged row
            k = int(sim.step)
            logged = (k + (-k) % self.log_every) < k + self.control_every
            diag = loop_diagnostics(cmd, controller, t) if logged else None
        except KeyboardInterrupt:
            raise
        except BaseException as e:  # the controller's own code: a fault, data kept
            fault = controller_fault(e, controller, "update", t)
            if fault is None:
                raise
            raise fault from e
        for name, val in diag or ():
            size = self._diag_sizes.setdefault(name, val.size)
            if size != val.size:
                raise ControllerFaultError(
                    controller_label(controller), t, "diagnostics", "ValueError",
                    f"diagnostic {name!r} has {val.size} values, {size} before")
        self._diag.append(diag)
        self._last_cmd = cmd
        self._apply(cmd, args, I, controller)

    def _apply(self, cmd, args: tuple | None, I: np.ndarray | None, who: object) -> None:
        """Hand a checked command to C++: a shipped loop's parameters, or a loop of its own.

        ``I``: the true currents (m,) [A], or None to read them where needed.
        """
        sim = self.sim
        if I is None and args is None:
            _, I = self.measurement()
        if args is not None:
            self.cmd = cmd
            # the loop state to write back before the next update: a robust loop's warm start,
            # a PI loop's integral when it has one
            self._writes_back = args[0] == "robust" or (args[0] == "pi" and bool(args[4].any()))
            ok = (sim.set_voltage_command(args[1], type(cmd).__name__) if args[0] == "voltage"
                  else sim.set_command(*args, type(cmd).__name__))
            if not ok:  # its voltages are not finite
                if I is None:
                    _, I = self.measurement()
                check_command(cmd, I, who)  # the python engine's error, word for word
                raise ControllerError(f"{controller_name(who)} returned non-finite "
                                      "voltages (computed in C++)")
        else:
            assert I is not None
            self.cmd = _OwnLoop(cmd)
            I_ref = (np.full(I.size, np.nan) if cmd.I_ref is None else
                     np.broadcast_to(np.asarray(cmd.I_ref, float), I.shape))
            sim.set_external_loop(I_ref, type(cmd).__name__)

    def _electrics(self) -> None:
        sim = self.sim
        assert isinstance(self.cmd, _OwnLoop)
        _, v, I = sim.state()
        t = float(sim.time)
        try:
            el = timed_call(self.timer, "current loop", self.plant.electrical_advance, I,
                            self.cmd.loop, v, self.dt_sim)
        except CurrentLoopError as e:
            sim.fail_electrics(str(e))
            return
        except KeyboardInterrupt:
            raise
        except BaseException as e:  # the controller's current loop
            fault = controller_fault(e, self.controller, None, t)
            if fault is None:
                raise
            raise fault from e
        sim.set_electrics(el.I, el.I_mean, el.voltage, el.saturated, el.v_peak, el.I_peak,
                          np.ascontiguousarray(el.energy, float).ravel())

    def result(self, wall_time: float = float("nan")):
        """The :class:`~mobman_pin.sim.loop.SimulationResult` of the steps run so far."""
        from mobman_pin.sim.loop import SimulationResult

        sim = self.sim
        li = sim.log_rows
        error = None
        if sim.fault is not None:
            time_, signal, value, bound = sim.fault
            if signal.startswith("measurement "):  # a sensor's non-finite output, in words
                signal, value = measurement_signal(signal.split()[1], value), float("nan")
            error = SimulationDivergedError(time_, signal, value, bound)
        extra_units = self.info.get("units", {})
        signals = {k: (arr[:li], SIGNAL_UNITS.get(k, extra_units.get(k, "")))
                   for k, arr in self.logs.items()}
        if self.external and self._diag:
            if self._diag[-1] is None:  # the last update (a failing sample may log it)
                last = loop_diagnostics(self._last_cmd, self.controller, sim.time)
                self._diag[-1] = last
                for name, val in last:
                    self._diag_sizes.setdefault(name, val.size)
            # each logged row gets the diagnostics of the update in force at its time
            rows = np.rint(self.logs["t"][:li] / self.dt_sim).astype(np.int64) // self.control_every
            rows = np.minimum(rows, len(self._diag) - 1)
            for name, size in self._diag_sizes.items():
                arr = np.full((li, size), np.nan)
                for i, j in enumerate(rows.tolist()):
                    for nm, val in self._diag[j] or ():
                        if nm == name:
                            arr[i] = val
                            break
                signals[f"diag_{name}"] = (arr, "")
        info = dict(self.info)
        info.pop("units", None)
        if "contact_model" in info:
            info["contact_events"] = sim.contact_events
        plant = self.plant
        info.update(wall_time_s=wall_time, steps=sim.step, saturated_steps=sim.saturated_steps,
                    current_loop=sim.loop_name or None)
        if plant is not None:
            info["figures"] = figures_dict(sim.figures, plant.torque_per_current,
                                           list(plant.model.robot.actuated_joints))
            core = sim.energy
            info["energy"] = energy_dict(
                core, list(plant.model.robot.actuated_joints),
                mechanics_ledger(core, signals, plant.model, info.get("contact_events")))
        return SimulationResult(signals, info, error)


class _OwnLoop:
    """A controller's own current loop (run in Python at every step)."""

    def __init__(self, loop):
        self.loop = loop


def _placeholder_controller(nominal) -> dict:
    """A valid compiled-controller description that is never run (external mode)."""
    cm = nominal.model
    nz, k, m = cm.p - cm.k, cm.k, nominal.motors.n_motors
    z = np.zeros
    mot = nominal.motors
    robot = cm.robot
    return {"motion": "pd", "force": "nominal", "drive": "voltage", "schedule": False,
            "gains": {"K_p": z(nz), "K_v": z(nz), "K_f": z(k), "K_fI": z(k), "K_d": z(m),
                      "tau_filter": 1e-3, "alpha": z(3), "K_iI": z(m)},
            "motors": {key: np.atleast_1d(np.asarray(getattr(mot, key), float)) * np.ones(m)
                       for key in ("L_a", "R_a", "K_e", "K_N", "G_r")},
            "motor_q_index": [int(i) for i in robot.joint_indices(robot.actuated_joints)],
            "zeta_q_index": [int(i) for i in cm.zeta_indices]}


def prepare(plant, controller, nominal, reference, q0: np.ndarray, v0: np.ndarray,
            duration: float, *, dt_sim: float = DT_SIM, dt_control: float = DT_CONTROL,
            log_every: int = LOG_EVERY, residual_bound: float = RESIDUAL_BOUND, I0: np.ndarray | None = None,
            project: bool = True, integrator: str = DEFAULT_INTEGRATOR,
            update_limit_s: float | None = None, pause: bool = False) -> CompiledRun:
    """Build the compiled run of :func:`simulate_compiled`'s arguments; nothing is run yet.

    With ``pause`` the run stops at every control instant for a command
    (:attr:`CompiledRun.waiting`, :meth:`CompiledRun.command`: the stepping API,
    :mod:`mobman_pin.sim.stepping`), whichever controller it has.

    It resets the controller (a Python controller with a :class:`CompiledTermsModel` as its
    nominal model), tabulates the reference and the disturbance, and allocates the logs. A
    controller whose ``reset`` raises gives a run whose result holds the
    :class:`~mobman_pin.exceptions.ControllerFaultError` (``reset_fault``).

    Raises:
        CompiledEngineUnavailableError: a part has no compiled implementation (the message
            names it) or the extension cannot be used.
        ValueError: dt_control not a multiple of dt_sim, an unknown integrator.
    """
    from mobman_pin.control import NominalModel

    if integrator not in INTEGRATORS:
        raise SimulationSetupError(f"integrator must be one of {INTEGRATORS}, got {integrator!r}")
    why = unsupported_reason(plant, controller, nominal, project=project, integrator=integrator)
    if why is not None:
        raise _engine.CompiledEngineUnavailableError(
            f"the compiled engine cannot run this simulation: {why}; use engine='python'")
    ce = int(round(dt_control / dt_sim))
    if ce < 1 or abs(ce * dt_sim - dt_control) > 1e-9 * dt_control:
        raise SimulationSetupError(f"dt_control ({dt_control} s) must be a multiple of dt_sim ({dt_sim} s)")
    n_steps = int(round(duration / dt_sim))
    model = plant.model
    n, m, k_h, l_ = model.n, plant.motors.n_motors, model.k, model.l
    nz = model.zeta_indices.size
    q0 = np.array(q0, float)
    v0 = np.array(v0, float)
    I0 = np.zeros(m) if I0 is None else np.array(I0, float)
    _SHIPPED.clear()  # classes may have changed since the last run
    external = controller_reason(controller) is not None
    core = _engine.load_core()
    assert core is not None  # unsupported_reason checked it
    if nominal.model.shares_with(model):  # the controller's model is its own (issue 30)
        nominal = NominalModel(nominal.model.detached(), nominal.motors)
    plant_kw = _engine.compiled_model_kwargs(model)
    nominal_kw = _engine.compiled_model_kwargs(nominal.model)
    shared = _same_kwargs(plant_kw, nominal_kw)
    # two objects even for one model: each keeps its own terms and Pinocchio data
    plant_cm = core.ConstrainedModel(**plant_kw)
    nominal_cm = core.ConstrainedModel(**nominal_kw)
    reset_fault = None
    from mobman_pin.sim.faults import UpdateTimer

    timer = UpdateTimer(update_limit_s)  # every call into the controller's code is timed
    if external:
        seen = NominalModel(CompiledTermsModel(nominal.model, nominal_cm), nominal.motors,
                            mirror=_mirror)
        reset_fault = reset_controller(controller, seen, 0.0, timer)
        desc = _placeholder_controller(nominal)
    else:
        controller.reset(nominal, 0.0)
        desc = compiled_controller(controller, nominal)
    mot = plant.motors
    sim = core.ClosedLoop(
        plant=plant_cm, nominal=nominal_cm, shared=shared,
        motors={"L_a": mot.L_a, "R_a": mot.R_a, "K_e": mot.K_e, "K_N": mot.K_N, "G_r": mot.G_r,
                "v_max": mot.v_max},
        motor_v_index=[int(i) for i in plant.drives.actuated_v_indices],
        controller=desc,
        settings={"dt_sim": float(dt_sim), "control_every": ce, "n_steps": n_steps,
                  "log_every": int(log_every), "residual_bound": float(residual_bound),
                  "baumgarte": float(plant.baumgarte), "substeps": int(plant.electrical_substeps),
                  "integrator": integrator},
        label=_controller_label(controller))
    if external or pause:
        sim.set_external(True)
    t_ctrl = (np.arange(n_steps // ce + 1) * ce) * dt_sim
    zt, zdt, zddt, lamt = _reference_table(reference, t_ctrl, nz, k_h)
    c = np.ascontiguousarray
    t_steps = np.arange(n_steps + 1) * dt_sim
    d_idx, d0, d1 = _disturbance_tables(plant.disturbance, t_steps, t_steps + dt_sim, n)
    sim.set_tables(c(zt, float), c(zdt, float), c(zddt, float), c(lamt, float), d_idx,
                   None if d0 is None else c(d0, float), None if d1 is None else c(d1, float))
    cm_ = plant.contact
    if cm_ is not None and not cm_.ideal:
        fr = cm_.friction
        sim.set_contact(unilateral=bool(cm_.unilateral), mu=float(fr.mu) if fr else 0.0,
                        viscous=float(fr.viscous) if fr else 0.0,
                        v_eps=float(fr.v_eps) if fr else 1e-3)
    sensors = _sensor_setup(plant, dt_control, n_steps // ce + 1)
    if sensors is not None:
        spec_s, noise_s = sensors
        sim.set_sensors(spec_s, **{key: (c(val, float) if isinstance(val, np.ndarray) else val)
                                   for key, val in noise_s.items()})
    n_log = n_steps // log_every + 1
    logs = allocate_logs(n_log, {"n": n, "m": m, "k": k_h, "l": l_, "nz": nz})
    extra_units: dict[str, str] = {}
    extras: list[str] = []
    if cm_ is not None and not cm_.ideal:
        if cm_.unilateral:
            extras.append("in_contact")
        if cm_.friction is not None and (cm_.friction.mu or cm_.friction.viscous):
            extras += ["friction_force", "friction_power"]
    if sensors is not None:
        extras += ["q_meas", "v_meas", "I_meas", "lambda_meas"]
    sizes = {"n": n, "m": m, "k": k_h, "l": l_, "nz": nz}
    for name in extras:
        unit, key = REALISM_LOGGED[name]
        size = sizes[key] if isinstance(key, str) else key
        logs[name] = (np.zeros(n_log, dtype=bool) if unit == "bool" else
                      np.full(n_log, np.nan) if size == 0 else np.full((n_log, size), np.nan))
        extra_units[name] = unit
    if not external:
        # the diagnostics HybridController.update attaches, in its order
        diag = {"e_zeta": nz, "e_lambda": k_h, "u_a": nz, "u_b": k_h}
        if desc["motion"] in ("passivity", "robust"):
            diag["r"] = nz
        diag["I_d"] = m
        if desc["schedule"]:
            diag["delta"] = 1
        for name, size in diag.items():
            logs[f"diag_{name}"] = np.full((n_log, size), np.nan)
    sim.set_logs(logs, n_log)
    sim.start(q0, v0, I0)
    info = {"dt_sim": dt_sim, "dt_control": dt_control, "log_every": log_every,
            "engine": "compiled", "integrator": integrator,
            "electrical_substeps": plant.electrical_substeps,
            "joint_names": list(model.robot.joint_names),
            "motor_joints": list(model.robot.actuated_joints),
            "motion_coordinates": list(model.motion),
            "shared_model": shared,
            "controller_runs": ("python (its update called from the compiled loop: "
                                f"{controller_reason(controller)})" if external else "compiled"),
            "units": extra_units}
    if cm_ is not None and not cm_.ideal:
        info["contact_model"] = cm_.describe()
    if sensors is not None:
        info["sensors"] = plant.sensors.channels()
    return CompiledRun(sim, logs, info, duration, plant=plant, controller=controller,
                       reference=reference, dt_sim=dt_sim, control_every=ce, external=external,
                       update_limit_s=update_limit_s, reset_fault=reset_fault, timer=timer,
                       pause=pause)


def simulate_compiled(plant, controller, nominal, reference, q0: np.ndarray, v0: np.ndarray,
                      duration: float, *, dt_sim: float = DT_SIM, dt_control: float = DT_CONTROL,
                      log_every: int = LOG_EVERY, residual_bound: float = RESIDUAL_BOUND,
                      I0: np.ndarray | None = None, progress: bool = True, project: bool = True,
                      integrator: str = DEFAULT_INTEGRATOR, update_limit_s: float | None = None):
    """:func:`mobman_pin.sim.loop.simulate` on the compiled engine.

    It has the same arguments, units and result; ``info["engine"] == "compiled"``,
    ``info["shared_model"]`` says whether the controller read the plant's Pinocchio results,
    and ``info["controller_runs"]`` whether the controller ran in C++ or was called from the
    loop (:func:`controller_reason`). The loop runs without the GIL, in chunks of
    :data:`CHUNK` steps between progress-bar updates (with a Python controller, between its
    updates).

    Ctrl-C stops the loop at the end of its chunk and returns the run up to then, marked
    interrupted. A Python controller's faults are returned as in simulate() (a
    :class:`~mobman_pin.exceptions.ControllerFaultError` in ``error``, the data up to then).

    Raises:
        CompiledEngineUnavailableError: a part has no compiled implementation (the message
            names it) or the extension cannot be used.
        ValueError: dt_control not a multiple of dt_sim, an unknown integrator.
        ControllerError, ActuationError, SingularPartitionError: as simulate() raises them.
    """
    from mobman_pin.sim.progress import progress as _progress

    run = prepare(plant, controller, nominal, reference, q0, v0, duration, dt_sim=dt_sim,
                  dt_control=dt_control, log_every=log_every, residual_bound=residual_bound,
                  I0=I0, project=project, integrator=integrator, update_limit_s=update_limit_s)
    from mobman_pin.sim.faults import numerical_faults, numerical_signal

    wall0 = time.perf_counter()
    # a chunk is tens of milliseconds of work: the bar looks at the clock after each one
    bar = _progress(duration, enabled=progress, check_every=1)
    fault: BaseException | None = None
    interrupted = False
    try:
        run.timer.__enter__()
        if run.reset_fault is not None:
            raise run.reset_fault
        # a SIGINT is raised here when a chunk (CHUNK steps in C++, without the GIL) returns
        _advance(run, bar, duration)
    except KeyboardInterrupt:  # Ctrl-C: the data up to now is returned, marked interrupted
        acknowledge_interrupt()
        interrupted = True
    except ControllerFaultError as e:  # a Python controller's own code: the data up to then
        fault = e
    except numerical_faults() as e:  # a singular KKT system or partition mid-run: a divergence
        fault = e
    finally:
        run.timer.__exit__()
        bar.close()
    res = run.result(time.perf_counter() - wall0)
    if isinstance(fault, ControllerFaultError):
        res.error = fault
    elif fault is not None and res.error is None:
        res.error = SimulationDivergedError(run.sim.time, numerical_signal(fault), float("nan"))
    if interrupted:
        res.info.update(interrupted=True, interrupted_at_s=float(run.sim.time))
    return res


def _advance(run: CompiledRun, bar, duration: float) -> None:
    """Runs ``run`` chunk by chunk to its end, updating the bar after each chunk.

    A chunk is CHUNK steps, run in C++ without the GIL.
    """
    from mobman_pin.sim.faults import interrupt_pending

    while not run.done:
        if interrupt_pending():  # a Ctrl-C that an import or a library swallowed
            raise KeyboardInterrupt
        run.advance(CHUNK)
        bar.update(min(run.sim.time, duration))

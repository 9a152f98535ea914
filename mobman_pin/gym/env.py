"""The force/motion task as a Gymnasium environment: :class:`ForceMotionEnv`.

One environment step is one control period of the scenario (``dt_control``, 0.5 ms on the
paper's task; ``periods_per_step`` holds an action for more), advanced by a
:class:`mobman_pin.Simulation` on the scenario's engine: the same plant, drives, sensor models,
contact model and numbers as ``mobman simulate``.

**Action** (``action=``), a float64 ``Box`` of one value per motor, in the order of
``env.unwrapped.motor_names``:

* ``"current"`` (default): the motors' current references I_ref [A]. The shipped PI current
  loop (:class:`~mobman_pin.control.current_loops.PICurrentLoop`) turns them into voltages
  between two steps, v = v_ff - K_p (I - I_ref) - K_i z, with the nominal feed-forward
  v_ff = R_0 I_ref + K_e0 G_r q'_motor (``feedforward=True``; from the measured velocities)
  and its integral z kept across steps. The gains (``current_gains=(K_p, K_i)``) default to
  K_p = 10 V/A (the paper's K_d) and K_i = K_p R_0 / L_0 [V/(A s)] (the integral's zero on
  the nominal electrical pole).
* ``"voltage"``: the motor voltages [V] themselves
  (:class:`~mobman_pin.control.current_loops.VoltageOutput`), held over the step.
* ``"residual"``: a correction [A] added to the current reference of the scenario's own
  controller (the shipped robust controller on the paper's task): each step the controller
  computes its command from the step's measurement and reference as in ``simulate``, and its
  ``I_ref`` becomes ``I_ref + action``. A zero action is the shipped controller exactly.

The bounds are the drives' limits (``env.unwrapped.action_limit``): the rated current per motor
for ``"current"`` and ``"residual"``, the supply voltage for ``"voltage"``; where a drive gives
none (the paper robot's URDF has no effort limits and its motors no supply) the bound is
:data:`FALLBACK_CURRENT` [A] or :data:`FALLBACK_VOLTAGE` [V]; ``action_limit=`` overrides
them (one number or one per motor, in the action's unit). An action outside is clipped. With
``normalize=True`` the action space is [-1, 1] per motor, scaled by the bounds.

**Observation**: what the controller would get, with the reference, as one flat float64
vector (:class:`ObservationLayout`: ``env.unwrapped.layout`` names every slice, its units and
its scale). For a robot of n coordinates, m motors, k contacts and p - k motion coordinates:

| name | size | what | scale |
|---|---|---|---|
| t | 1 | time [s] | duration |
| q | n | measured positions [m, rad] (the scenario's sensors) | 1 |
| v | n | measured velocities [m/s, rad/s] | 1 |
| I | m | measured motor currents [A] | current bound |
| lambda | k | measured contact force [N] | force scale |
| zeta_d | p - k | desired motion coordinates [m, rad] | 1 |
| zeta_dot_d | p - k | their rate [m/s, rad/s] | 1 |
| lambda_d | k | desired contact force [N] | force scale |
| e_zeta | p - k | measured zeta - zeta_d [m, rad] | 1 |
| e_zeta_dot | p - k | measured zeta' - zeta_d' [m/s, rad/s] | 1 |
| e_lambda | k | measured lambda - lambda_d [N] | force scale |

zeta are the motion coordinates (joint coordinates: ``layout.motion``), so zeta = q[zeta
indices]. With ``normalize=True`` each entry is divided by its scale (the force scale is the
largest of 1 N and |lambda_d| at t = 0).

**Reward** (:class:`RewardWeights`), from the plant's truth, not the sensors: per step of
length dt (= periods_per_step dt_control) at its end,

    r = -dt (w_tracking ||zeta - zeta_d||^2 + w_force ||lambda_h - lambda_d||^2
             + w_effort ||I / I_bound||^2)  -  w_fault [a fault ended the episode],

so an episode's return is minus the time integral of the cost (independent of dt), less the
fault penalty. ``info`` holds the three terms (``"tracking"``, ``"force"``, ``"effort"``, each
as the step's share of the reward), the time and the step's events.

**Episodes**: ``terminated`` on a fault (the run diverged, a constraint residual past its bound,
a current loop that failed: ``info["fault"]`` says which) and on contact loss when
``terminate_on_contact_loss`` (default: when the scenario's contact is unilateral, i.e. the
tool can leave the surface); ``truncated`` when the scenario's duration is reached.
``reset(seed=s)`` seeds the sensor noise with s (as the scenario's ``[simulation] seed`` would);
``reset()`` without a seed draws the next seed from the environment's generator (the first one
without any seed keeps the scenario's own), so a seeded sequence of episodes repeats.

**Rendering**: ``render_mode="html"``: :meth:`ForceMotionEnv.render` builds the browser replay
page (:mod:`mobman_pin.replay`) of the episode so far and returns its HTML text; with
``render_path=`` it also writes it there.
"""

from __future__ import annotations

import math
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import gymnasium
import numpy as np
from gymnasium import spaces

from mobman_pin.control.current_loops import CurrentLoop, PICurrentLoop, VoltageOutput
from mobman_pin.exceptions import MobmanError
from mobman_pin.scenarios.stepping import Simulation

if TYPE_CHECKING:
    from mobman_pin.scenarios import Scenario

__all__ = ["ACTIONS", "FALLBACK_CURRENT", "FALLBACK_VOLTAGE", "ForceMotionEnv",
           "ObservationLayout", "RewardWeights", "load_env_scenario"]

#: The action kinds (the ``action`` option).
ACTIONS = ("current", "voltage", "residual")

FALLBACK_CURRENT = 50.0
"""The current bound [A] of a drive without a rated current (the paper robot: its URDF gives no
effort limits; the shipped robust controller needs 34 A at the start of the paper's task)."""

FALLBACK_VOLTAGE = 300.0
"""The voltage bound [V] of a drive without a supply limit (the paper's motors: the shipped
robust controller applies up to 265 V in the first substeps of the paper's task)."""

#: The current loop's proportional gain by default [V/A] (the paper's K_d).
DEFAULT_K_P = 10.0

@dataclass(frozen=True)
class RewardWeights:
    """The weights of the reward's terms (see the module docstring).

    Attributes:
        tracking: w_tracking on ||zeta - zeta_d||^2 [1/(m^2 s)] (rad for angles).
        force: w_force on ||lambda_h - lambda_d||^2 [1/(N^2 s)].
        effort: w_effort on ||I / I_bound||^2 [1/s] (I_bound the current bound per motor).
        fault: w_fault, the one-off penalty when a fault ends the episode [-].
    """

    tracking: float = 100.0
    force: float = 1.0
    effort: float = 0.01
    fault: float = 100.0

    def __post_init__(self) -> None:
        for name in ("tracking", "force", "effort", "fault"):
            value = float(getattr(self, name))
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"reward weight {name} must be a finite number >= 0, got "
                                 f"{getattr(self, name)!r}")
            object.__setattr__(self, name, value)

    @classmethod
    def of(cls, value: RewardWeights | dict[str, float] | None) -> RewardWeights:
        """Weights from weights, a dict of some of them (the rest default) or None."""
        if value is None:
            return cls()
        if isinstance(value, RewardWeights):
            return value
        unknown = sorted(set(value) - {"tracking", "force", "effort", "fault"})
        if unknown:
            raise ValueError(f"unknown reward weights {unknown}: the weights are tracking, "
                             "force, effort and fault")
        return cls(**{k: float(v) for k, v in value.items()})


@dataclass(frozen=True)
class ObservationLayout:
    """Where each part of the flat observation is, its units and scale.

    Attributes:
        slices: name -> (start, stop) in the observation vector, in order.
        units: name -> the units of its entries.
        scale: (size,) the divisor of each entry with ``normalize=True`` (1 otherwise kept
            here for reference).
        joint_names: the robot's coordinates (the order of q and v).
        motor_names: the motors (the order of I and of the action).
        motion: the motion coordinates zeta (the order of zeta_d, e_zeta, ...).
    """

    slices: dict[str, tuple[int, int]]
    units: dict[str, str]
    scale: np.ndarray
    joint_names: tuple[str, ...]
    motor_names: tuple[str, ...]
    motion: tuple[str, ...]

    @property
    def size(self) -> int:
        """Length of the observation vector."""
        return max(stop for _, stop in self.slices.values())

    def part(self, obs: np.ndarray, name: str) -> np.ndarray:
        """The entries ``name`` of an observation (a view): ``layout.part(obs, "e_zeta")``."""
        start, stop = self.slices[name]
        return obs[..., start:stop]

    def table(self) -> str:
        """The layout as text, one line per part: name, slice, units."""
        return "\n".join(f"{name:<11} [{a}:{b}]  {self.units[name]}"
                         for name, (a, b) in self.slices.items())


def load_env_scenario(scenario: Scenario | str | Path) -> Scenario:
    """A scenario from a parsed one, a shipped name (``"paper"``) or a path to a TOML file."""
    from mobman_pin.scenarios import Scenario, load_scenario

    if isinstance(scenario, Scenario):
        return scenario
    p = Path(scenario)
    if not p.is_file() and isinstance(scenario, str) and "/" not in scenario:
        from mobman_pin.resources import scenario_path

        p = scenario_path(scenario)
    return load_scenario(p)


def _bound(given: float | Sequence[float] | np.ndarray | None, drive: np.ndarray | None,
           fallback: float, m: int, what: str) -> np.ndarray:
    """The action bound per motor: the given one, else the drive's, else the fallback."""
    if given is not None:
        b = np.broadcast_to(np.asarray(given, dtype=float), (m,)).copy()
        if not (np.isfinite(b).all() and (b > 0).all()):
            raise ValueError(f"action_limit must be finite numbers > 0 ({what}), one or {m}; "
                             f"got {np.asarray(given).tolist()}")
        return b
    b = np.full(m, fallback)
    if drive is not None:
        d = np.asarray(drive, dtype=float).reshape(-1)
        if d.size == m:
            ok = np.isfinite(d) & (d > 0)
            b[ok] = d[ok]
    return b


def _limit(limits: Any, *names: str) -> np.ndarray | None:
    """The first of the named per-motor limits that the simulation's ``limits`` gives."""
    for name in names:
        value = (limits.get(name) if isinstance(limits, dict) else getattr(limits, name, None))
        if value is not None:
            return np.asarray(value, dtype=float)
    return None


class ForceMotionEnv(gymnasium.Env[np.ndarray, np.ndarray]):
    """A scenario's force/motion task as a Gymnasium environment (see the module docstring).

    Registered as ``mobman/ForceMotion-v0`` (the paper's task, scenario ``"paper"``);
    ``gymnasium.make("mobman/ForceMotion-v0", scenario=...)`` builds it for any scenario.

    Args:
        scenario: A shipped scenario's name (``"paper"``), a path to a scenario file, or a
            parsed :class:`~mobman_pin.scenarios.Scenario`.
        action: ``"current"`` (current references [A] through the PI current loop),
            ``"voltage"`` (motor voltages [V]) or ``"residual"`` (a correction [A] to the
            scenario's controller's current reference).
        engine: ``"compiled"``, ``"python"`` or None (the scenario's or the default choice).
        controller: The controller of ``"residual"`` (None: the scenario's); a
            :class:`~mobman_pin.control.Controller` or a name.
        reward: :class:`RewardWeights`, or a dict of some weights.
        normalize: Actions in [-1, 1] and observations divided by their scales.
        current_gains: (K_p [V/A], K_i [V/(A s)]) of the PI current loop of ``"current"``,
            each one number or one per motor; None: the defaults above.
        feedforward: Add the nominal feed-forward R_0 I_ref + K_e0 G_r q'_motor [V] to the
            PI loop of ``"current"``.
        action_limit: The action bound per motor (one number or m), in the action's unit
            [A or V]; None: the drives' limits.
        periods_per_step: Control periods one step holds its action for (>= 1).
        terminate_on_contact_loss: End the episode (terminated) at a contact loss; None: when
            the scenario's contact is unilateral.
        render_mode: None or ``"html"``.
        render_path: Where :meth:`render` also writes the replay page (an ``.html`` path),
            or None.
        **simulation_options: Passed to :class:`mobman_pin.Simulation` (e.g. ``duration=``
            [s] to shorten the episodes).
    """

    metadata: dict[str, Any] = {"render_modes": ["html"], "render_fps": 25}

    def __init__(self, scenario: Scenario | str | Path = "paper", *, action: str = "current",
                 engine: str | None = None, controller: Any = None,
                 reward: RewardWeights | dict[str, float] | None = None,
                 normalize: bool = False,
                 current_gains: tuple[Any, Any] | None = None, feedforward: bool = True,
                 action_limit: float | Sequence[float] | None = None,
                 periods_per_step: int = 1,
                 terminate_on_contact_loss: bool | None = None,
                 render_mode: str | None = None, render_path: str | Path | None = None,
                 **simulation_options: Any) -> None:
        if action not in ACTIONS:
            raise ValueError(f"action must be one of {ACTIONS}, got {action!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of "
                             f"{self.metadata['render_modes']}, got {render_mode!r}")
        if not (isinstance(periods_per_step, int) and periods_per_step >= 1):
            raise ValueError(f"periods_per_step must be an integer >= 1, got "
                             f"{periods_per_step!r}")
        self.scenario = load_env_scenario(scenario)
        self.action_kind = action
        self.render_mode = render_mode
        self.render_path = Path(render_path) if render_path is not None else None
        self.weights = RewardWeights.of(reward)
        self.normalize = bool(normalize)
        self.feedforward = bool(feedforward)
        self.periods_per_step = periods_per_step
        unilateral = bool(getattr(self.scenario.contact, "unilateral", False))
        self.terminate_on_contact_loss = (unilateral if terminate_on_contact_loss is None
                                          else bool(terminate_on_contact_loss))
        sim = Simulation(self.scenario, engine=engine, controller=controller, progress=False,
                         **simulation_options)
        self.simulation = sim
        first = sim.reset()
        m = int(sim.n_motors)
        self.motor_names = tuple(sim.motor_names)
        self.dt = float(sim.dt_control) * periods_per_step
        self.duration = float(sim.duration)
        self._controller = sim.controller
        nominal = sim.nominal
        cm = nominal.model
        robot = cm.robot
        mv = np.asarray(robot.joint_indices(robot.actuated_joints), dtype=np.intp)
        contiguous = mv.size and np.array_equal(mv, np.arange(mv[0], mv[0] + mv.size))
        #: the motors' velocities in v: a slice when they are one run of coordinates (cheaper)
        self._motor_v: np.ndarray | slice = (slice(int(mv[0]), int(mv[0]) + mv.size)
                                             if contiguous else mv)
        self._zeta = np.asarray(cm.zeta_indices, dtype=np.intp)
        mot = nominal.motors
        self._R0 = np.array(np.broadcast_to(mot.R_a, (m,)), dtype=float)
        self._Ke0Gr = np.array(np.broadcast_to(mot.K_e * mot.G_r, (m,)), dtype=float)
        self._Gr = np.array(np.broadcast_to(mot.G_r, (m,)), dtype=float)
        if current_gains is None:
            K_p = np.full(m, DEFAULT_K_P)
            K_i = K_p * self._R0 / np.broadcast_to(np.asarray(mot.L_a, float), (m,))
        else:
            K_p = np.broadcast_to(np.asarray(current_gains[0], float), (m,)).copy()
            K_i = np.broadcast_to(np.asarray(current_gains[1], float), (m,)).copy()
        if not (np.isfinite(K_p).all() and np.isfinite(K_i).all() and (K_p >= 0).all()
                and (K_i >= 0).all()):
            raise ValueError(f"current_gains must be finite numbers >= 0, got "
                             f"K_p = {K_p.tolist()}, K_i = {K_i.tolist()}")
        self.current_gains = (K_p, K_i)
        limits = sim.limits
        current = _bound(action_limit if action != "voltage" else None,
                         _limit(limits, "current", "I_rated", "rated_current"),
                         FALLBACK_CURRENT, m, "A")
        if action == "voltage":
            self.action_limit = _bound(action_limit, _limit(limits, "voltage", "v_max",
                                                            "supply"),
                                       FALLBACK_VOLTAGE, m, "V")
        else:
            self.action_limit = current
        self._current_bound = current
        self._low = -self.action_limit
        w = self.weights
        self._w = (-self.dt * w.tracking, -self.dt * w.force, -self.dt * w.effort)
        self._inv_current2 = 1.0 / (current * current)
        if action == "residual" and getattr(self._controller.update(
                first.measurement, first.reference), "I_ref", None) is None:
            raise MobmanError(
                f"action='residual' needs a controller whose command has a current reference "
                f"(I_ref); {type(self._controller).__name__}'s has none (a VoltageOutput?)")
        self.layout = self._make_layout(first, robot, cm)
        self._inv_scale = 1.0 / self.layout.scale
        # the reward's three terms as one product with the squared observation (no sensors)
        W = np.zeros((3, self.layout.size))
        for row, (name, weight) in enumerate((("e_zeta", self._w[0]),
                                              ("e_lambda", self._w[1]))):
            W[row, slice(*self.layout.slices[name])] = weight
        W[2, slice(*self.layout.slices["I"])] = self._w[2] * self._inv_current2
        self._W = W
        low = -np.ones(m) if self.normalize else -self.action_limit
        self.action_space = spaces.Box(low=low, high=-low, dtype=np.float64)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(self.layout.size,),
                                            dtype=np.float64)
        #: whether the measurement differs from the truth (the reward reads the true state)
        self._sensors = getattr(self.scenario, "sensors", None) is not None
        self._M_fields: np.ndarray | None = None  # the observation's maps (_observe)
        self._fast: tuple[Any, ...] | None = None
        self._last = first
        self._loop: PICurrentLoop | None = None
        self._seeded = False
        self._episodes = 0
        self._done = False

    @property
    def last_step(self) -> Any:
        """The simulation's Step of the latest reset or step.

        The true and measured contact force, the constraint residuals, the events (see
        :class:`mobman_pin.Simulation`).
        """
        return self._last

    # -- spaces -----------------------------------------------------------------------------

    def _make_layout(self, first: Any, robot: Any, cm: Any) -> ObservationLayout:
        n = len(first.measurement.q)
        m = len(self.motor_names)
        k = len(first.measurement.lambda_h)
        z = len(self._zeta)
        parts = [("t", 1, "s"), ("q", n, "m, rad"), ("v", n, "m/s, rad/s"), ("I", m, "A"),
                 ("lambda", k, "N"), ("zeta_d", z, "m, rad"), ("zeta_dot_d", z, "m/s, rad/s"),
                 ("lambda_d", k, "N"), ("e_zeta", z, "m, rad"), ("e_zeta_dot", z, "m/s, rad/s"),
                 ("e_lambda", k, "N")]
        slices: dict[str, tuple[int, int]] = {}
        start = 0
        for name, size, _ in parts:
            slices[name] = (start, start + size)
            start += size
        force_scale = max(1.0, float(np.max(np.abs(first.reference.lambda_d), initial=0.0)))
        scale = np.ones(start)
        scale[slices["t"][0]] = max(self.duration, 1e-9)
        scale[slice(*slices["I"])] = self._current_bound
        for name in ("lambda", "lambda_d", "e_lambda"):
            scale[slice(*slices[name])] = force_scale
        return ObservationLayout(slices, {name: unit for name, _, unit in parts}, scale,
                                 tuple(robot.joint_names), self.motor_names, tuple(cm.motion))

    #: the measurement's and the reference's fields the observation reads, in this order
    _MEAS_FIELDS = ("q", "v", "I", "lambda_h")
    _REF_FIELDS = ("zeta", "zeta_dot", "lambda_d")

    def _observation_map(self, sizes: dict[str, tuple[int, int]]) -> np.ndarray:
        """The observation as a linear map of x = [t, the fields at ``sizes``' places].

        A 0/1/-1 matrix (every row one entry, or one entry minus another), so ``M.dot(x)`` is
        the observation exactly (x - y and x * 1 are exact in floating point).
        """
        lay = self.layout
        n_x = 1 + max(b for _, b in sizes.values())
        M = np.zeros((lay.size, n_x))
        M[lay.slices["t"][0], 0] = 1.0

        def put(part: str, field: str, idx: np.ndarray | None = None, sign: float = 1.0
                ) -> None:
            a, b = sizes[field]
            cols = 1 + (np.arange(a, b) if idx is None else a + idx)
            rows = np.arange(*lay.slices[part])
            M[rows, cols] += sign

        for part, field in (("q", "q"), ("v", "v"), ("I", "I"), ("lambda", "lambda_h"),
                            ("zeta_d", "zeta"), ("zeta_dot_d", "zeta_dot"),
                            ("lambda_d", "lambda_d")):
            put(part, field)
        for part, field, ref in (("e_zeta", "q", "zeta"), ("e_zeta_dot", "v", "zeta_dot"),
                                 ("e_lambda", "lambda_h", "lambda_d")):
            put(part, field, self._zeta if field != "lambda_h" else None)
            put(part, ref, sign=-1.0)
        return M

    def _observe_fields(self, st: Any) -> np.ndarray:
        """The raw observation from the Step's named fields (any engine)."""
        meas, ref = st.measurement, st.reference
        parts = [getattr(meas, f) for f in self._MEAS_FIELDS]
        parts += [getattr(ref, f) for f in self._REF_FIELDS]
        if self._M_fields is None:
            sizes, start = {}, 0
            for f, x in zip(self._MEAS_FIELDS + self._REF_FIELDS, parts, strict=True):
                sizes[f] = (start, start + len(x))
                start += len(x)
            self._M_fields = self._observation_map(sizes)
        return self._M_fields.dot(np.concatenate([(meas.t,), *parts]))

    def _observe(self, st: Any, scaled: bool = True) -> np.ndarray:
        """The observation of a Step (see the module docstring for its layout)."""
        meas, ref = st.measurement, st.reference
        # the engines' packed Measurement and Reference (Measurement.packed): each a view of
        # one buffer with a layout; read as two blocks and mapped at once (the named fields
        # otherwise: the same numbers)
        md, rd = meas.__dict__, ref.__dict__
        ml, rl = md.get("layout_"), rd.get("layout_")
        if ml is not None and rl is not None:
            fast = self._fast  # (the layouts themselves, kept: compared by identity)
            if fast is None or fast[0] is not ml or fast[1] is not rl:
                fast = self._fast = (ml, rl, *self._packed_map(ml, rl))
            _, _, m_end, M = fast
            if M is not None:
                obs = M.dot(np.concatenate(((meas.t,), md["buffer_"][:m_end], rd["buffer_"])))
            else:
                obs = self._observe_fields(st)
        else:
            obs = self._observe_fields(st)
        if scaled and self.normalize:
            obs *= self._inv_scale
        return obs

    def _packed_map(self, ml: dict[str, tuple[int, int]], rl: dict[str, tuple[int, int]]
                    ) -> tuple[int, np.ndarray | None]:
        """The measurement block's end and the map for packed layouts.

        (0, None) when the measurement's fields are not its buffer's first entries.
        """
        try:
            m_end = max(ml[f][1] for f in self._MEAS_FIELDS)
            if min(ml[f][0] for f in self._MEAS_FIELDS) != 0:
                return 0, None
            r_end = max(b for _, b in rl.values())
            sizes = {f: ml[f] for f in self._MEAS_FIELDS}
            sizes.update({f: (m_end + rl[f][0], m_end + rl[f][1]) for f in self._REF_FIELDS})
        except (KeyError, TypeError, ValueError):
            return 0, None
        M = self._observation_map(sizes)
        if M.shape[1] != 1 + m_end + r_end:  # a reference row longer than its layout
            M = np.hstack([M, np.zeros((M.shape[0], 1 + m_end + r_end - M.shape[1]))])
        return m_end, M

    # -- the Gymnasium API ------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode at the scenario's initial state (t = 0).

        Args:
            seed: Seeds the environment's generator and the sensor noise (the scenario's
                ``[simulation] seed`` for this episode); None: the next seed from the
                generator (the scenario's own on the first episode of an unseeded
                environment).
            options: Not used (None or an empty dict).

        Returns:
            (the first observation, info with ``"t"`` [s] and ``"seed"`` (the sensor noise's
            seed, None: the scenario's)).
        """
        super().reset(seed=seed)
        if options:
            raise ValueError(f"ForceMotionEnv.reset takes no options, got {sorted(options)}")
        if seed is not None:
            sim_seed: int | None = int(seed)
            self._seeded = True
        elif self._seeded or self._episodes:
            sim_seed = int(self.np_random.integers(0, 2**31 - 1))
            self._seeded = True
        else:
            sim_seed = None
        st = self.simulation.reset(seed=sim_seed)
        self._last = st
        self._loop = None
        self._done = False
        self._episodes += 1
        return self._observe(st), {"t": float(st.t), "seed": sim_seed}

    def _command(self, a: np.ndarray) -> CurrentLoop:
        kind = self.action_kind
        last = self._last
        if kind == "current":
            meas = last.measurement
            v_ff = (self._R0 * a + self._Ke0Gr * meas.v[self._motor_v] if self.feedforward
                    else np.zeros_like(a))
            prev = self._loop
            K_p, K_i = self.current_gains
            loop = PICurrentLoop(v_ff, a, K_p, K_i, prev.z if prev is not None else None)
            self._loop = loop
            return loop
        if kind == "voltage":
            return VoltageOutput(a)
        cmd = self._controller.update(last.measurement, last.reference)
        cmd.I_ref = np.asarray(cmd.I_ref, dtype=float) + a
        return cmd

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Advance ``periods_per_step`` control periods with the action held.

        Args:
            action: (m,) current references [A], voltages [V] or current corrections [A]
                (``action``), in [-1, 1] with ``normalize``; clipped to the bounds.

        Returns:
            (observation, reward, terminated, truncated, info): info has ``"t"`` [s],
            ``"events"`` (the step's events: ``"saturation"``, ``"contact_loss"``, ...),
            ``"tracking"``, ``"force"``, ``"effort"`` (the reward's terms) and ``"fault"``
            (the fault's message, or None).

        Raises:
            RuntimeError: A step after the episode ended (reset first).
        """
        if self._done:
            raise RuntimeError("the episode has ended (terminated or truncated): call reset()")
        a = np.asarray(action, dtype=float)
        if self.normalize:
            a = a * self.action_limit
        a = np.minimum(np.maximum(a, self._low), self.action_limit)  # clip (a new array)
        if not math.isfinite(a.dot(a)):  # (inf is clipped: only NaN gets here)
            raise ValueError(f"the action must be finite, got {np.asarray(action).tolist()}")
        sim = self.simulation
        st = sim.step(self._command(a), n=self.periods_per_step)
        self._last = st
        events = st.events
        fault = st.fault is not None or ("fault" in events or "diverged" in events)
        terminated = fault or (self.terminate_on_contact_loss and "contact_loss" in events)
        truncated = st.done and not terminated
        self._done = terminated or truncated
        raw = self._observe(st, scaled=False)
        if self._sensors:  # the reward's errors from the plant's truth
            ref = st.reference
            q, _, I = sim.state()
            e_z = q[self._zeta] - ref.zeta
            e_f = st.force - ref.lambda_d
            w_t, w_f, w_e = self._w
            tracking = w_t * float(e_z.dot(e_z))
            force = w_f * float(e_f.dot(e_f))
            effort = w_e * float((I * I).dot(self._inv_current2))
        else:  # without sensor models the observation's errors and currents are the truth
            tracking, force, effort = self._W.dot(raw * raw).tolist()
        reward = tracking + force + effort
        if not math.isfinite(reward):
            tracking = force = effort = reward = 0.0
        if fault:
            reward -= self.weights.fault
        obs = raw * self._inv_scale if self.normalize else raw
        if terminated:
            obs = np.nan_to_num(obs, nan=0.0, posinf=1e300, neginf=-1e300)
        info = {"t": st.t, "events": events, "tracking": tracking, "force": force,
                "effort": effort,
                "fault": (f"{type(st.fault).__name__}: {st.fault}" if st.fault is not None
                          else ("fault" if fault else None))}
        return obs, reward, bool(terminated), bool(truncated), info

    def render(self) -> str | None:
        """The browser replay page of the episode so far (render_mode ``"html"``).

        Returns:
            The page's HTML text (also written to ``render_path`` when given), or None
            without a render mode.
        """
        if self.render_mode is None:
            gymnasium.logger.warn("render() without a render_mode: pass render_mode='html'")
            return None
        from mobman_pin.replay import build_replay, replay_run, save_replay
        from mobman_pin.results.rundir import load_run_robot

        sim = self.simulation
        if sim.result()["t"].size < 2:  # fewer than two samples logged: the present pose
            robot = sim.setup.robot
            q = sim.state()[0]
            html = build_replay(robot.model, robot.urdf_string(), robot.package_dirs,
                                np.full(1, sim.t), q[None, :],
                                title=f"{robot.name} t = {sim.t:g} s")
            if self.render_path is not None:
                save_replay(self.render_path, html)
            return html
        with tempfile.TemporaryDirectory(prefix="mobman-gym-") as tmp:
            run = Path(sim.save(Path(tmp) / "run"))
            robot = load_run_robot(run)
            out = self.render_path if self.render_path is not None else Path(tmp) / "replay.html"
            return Path(replay_run(run, out, robot)).read_text(encoding="utf-8")

    def close(self) -> None:
        """Release the simulation (a second close does nothing)."""
        sim = getattr(self, "simulation", None)
        if sim is not None:
            sim.close()
        super().close()

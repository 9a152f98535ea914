"""Scenario files: TOML descriptions of one simulation run, parsed into frozen dataclasses.

The package has four parts: :mod:`~mobman_pin.tables` (checked reading of TOML
tables), :mod:`~mobman_pin.scenarios.signals` (the time signals ζ_d(t), λ_d(t), d(t)),
:mod:`~mobman_pin.scenarios.specs` (one dataclass per section, and :class:`Scenario`) and
:mod:`~mobman_pin.scenarios.parse` (:func:`load_scenario`, :func:`parse_scenario`). Everything
public is importable from ``mobman_pin.scenarios``.

A scenario names the robot, the contact surface, the coordinate partition, the desired motion
and force, the initial state, the controller and its gains, the true and nominal plant, the
disturbance and the simulation rates. Every key is checked: an unknown key or a value of the
wrong type raises :class:`~mobman_pin.exceptions.ScenarioError` naming the full dotted key and the
file. Joint and frame names are checked against the robot later (:meth:`Scenario.check_names`),
when the robot is loaded.

Schema (units in brackets; "?" marks an optional key, with its default; every key, generated
from :mod:`mobman_pin.scenarios.schema` and tested against the parser, is in docs/scenarios.md)::

    name = "paper"                    # ? str, default: the file's stem
    description = "..."               # ? str, default ""

    [robot]
    spec = "paper"                    # str: a shipped or known name ("paper", "ur5", "panda",
                                      #   "tiago", ...) or a path ending in .urdf, relative to
                                      #   the scenario file
    wheel_radius = 0.1                # ? float [m], default: the URDF's
    locked_joints = {joint = 0.0}     # ? table joint name -> value [rad or m], default {}:
                                      #   joints of the URDF made fixed at that value
    wheel_joints = ["l", "r"]         # ? the two wheel joints [left, right], default: found
                                      #   by name ("wheel", not "caster")
    locked_prefixes = ["arm_left_"]   # ? joints so named locked at 0, default []
    srdf = "robot.srdf"               # ? disabled collision pairs, default: beside the URDF

    [contact]
    frame = "tip"                     # str: the frame that touches the surface
    normal = [0.0, 0.0, 1.0]          # 3 floats: plane normal n in the world frame (need not
                                      #   be unit: n and offset are divided by ||n||)
    offset = 0.7                      # float [m]: the plane is n . p = offset
    point = [0.0, 0.0, 0.0]           # ? 3 floats [m]: contact point in the frame
    unilateral = false                # ? bool, default false: the surface cannot pull (the
                                      #   tool separates when lambda_h < 0 and returns with an
                                      #   inelastic impact; python engine, mobman_pin/plant/contact.py)
    [contact.friction]                # ? friction at the contact point (python engine)
    mu = 0.0                          # ? Coulomb coefficient [-]
    viscous = 0.0                     # ? viscous coefficient [N s/m]
    v_eps = 1e-3                      # ? tanh regularization velocity [m/s] (> 0)

    [coordinates]                     # ? without it: the model's choice at the start pose
    independent = ["base_y", ...]     # joint names: the p independent coordinates of q
    motion = ["base_y", ...]          # joint names: the motion coordinates zeta (a subset of
                                      #   independent)
    dependent = ["arm_joint2"]        # ? joint names solved from the contact (independent
                                      #   minus motion), default [] = chosen automatically
    max_condition = 1e3               # ? float >= 10: a partition block's largest condition
                                      #   number along the run; past it the run stops (a
                                      #   divergence naming the coordinates), default 1e3

    [trajectory.<joint>]              # one table per coordinate that moves; a motion
                                      #   coordinate left out holds its start value; without
                                      #   [coordinates] any coordinate may be named (the
                                      #   partition is chosen with it moving)
    kind = "move"                     # offset + by s((t - start) / duration), quintic s:
                                      #   rest to rest (offset: the start value)
    # kind = "sine"                   # offset + amplitude e(t) sin(omega t + phase); e = 1,
                                      #   or with ramp [s] a quintic rise (starts at rest);
                                      #   a velocity step at t = 0 warns unless ramp = 0
    # kind = "cosine_ramp"            # offset + amplitude (1 - cos(omega t + phase))
    # kind = "constant"               # value (default: the start value)
    by = 0.3                          # move: [m or rad]
    duration = 4.0                    # move: [s]
    # start = 0.0                     # move: [s]
    # amplitude, omega, phase, offset, ramp: sine and cosine_ramp [m or rad, rad/s, rad, s]

    [force]                           # desired contact force lambda_d [N]
    kind = "constant"                 # ? "constant" (default), "step" or "ramp"
    setpoint = 10.0                   # [N]: the value (constant) or the final value
    # initial = 0.0                   # step/ramp: value before [N]
    # time = 1.0                      # step: switching time [s]
    # start = 0.0                     # ramp: start time [s]
    # duration = 1.0                  # ramp: rise time [s]

    [initial]                         # ? without it: pose = "auto"
    position = {base_y = 2.0, ...}    # ? joint name -> value [m or rad]; others 0, the
                                      #   dependent ones solved from the contact ("auto":
                                      #   held fixed by the inverse kinematics)
    velocity = {}                     # ? joint name -> value [m/s or rad/s], default 0
    pose = "joints"                   # ? "joints" | "auto" (inverse kinematics from the task
                                      #   below, mobman_pin.robot.startpose), default "joints", or
                                      #   "auto" when a task key is given
    base = [0.0, 0.0, 0.0]            # ? auto: base pose [m, m, rad], default 0
    contact_point = [0.5, 0.0, 0.4]   # ? auto: desired world contact point [m] (projected on
                                      #   the plane), default: in front of the arm
    approach = [0.0, 0.0, -1.0]       # ? auto: world direction of the tool axis, default
                                      #   -normal (6 free joints or more; none for fewer)
    allow_collisions = [["a", "b"]]   # ? auto: link pairs that may touch
    tool_axis = "auto"                # ? auto: "x" | "y" | "z" (signed) | 3 floats in the
                                      #   frame | "auto" (the last link's direction)

    [controller]                      # ? without it: "robust" with gains = "auto"
    name = "robust"                   # ? str: the controller to use, default "robust"
    gains = {K_p = [1.0, 1.0, 1.0]}   # table str -> number, list of numbers or "auto"
                                      #   (sized from the model); or gains = "auto" for all;
                                      #   checked by the controller, not here
    options = {force_law = "..."}     # ? table str -> str, bool or number, default {}
    [controller.auto]                 # ? settings of the automatic gains (mobman_pin.controllers.autogains)
    bandwidth = 60.0                  # ? [rad/s], default: the fastest mode at a quarter of
                                      #   its limit 0.5 / dt_control
    damping = 1.0                     # ? [-], default 1
    fastest_mode = 1000.0             # ? limit [1/s] on max eig(M_L^-1 K), default 0.5/dt_control
    contact_stiffness = 1e5           # ? [N/m] of a compliant contact, default rigid

    [plant.true]                      # ? the simulated robot
    mass_scale = 1.0                  # ? link masses x this [-]
    inertia_scale = 1.0               # ? link rotational inertias x this [-]
    link_mass_scale = {arm_joint1 = 1.2}   # ? joint name -> factor on the mass of the body
                                      #   that joint moves, after mass_scale [-], default {}
    link_inertia_scale = {}           # ? the same for rotational inertias [-], default {}
    [plant.true.motors]               # ? default: sized from the URDF (48 V), the paper's
                                      #   motors for the paper's robot or when a value is given
    sizing = "auto"                   # ? "auto" | "urdf" | "paper"
    supply = 48.0                     # ? [V] of sized drives
    L_a = 0.005                       # ? [H], one number or one per motor
    R_a = 2.5                         # ? [Ohm]
    K_e = 0.02                        # ? [V s/rad]
    K_N = 0.1                         # ? [N m/A]
    G_r = 100.0                       # ? [-]
    v_max = 120.0                     # ? [V], default: no limit
    J_m = 1e-5                        # ? rotor inertia [kg m^2] (>= 0) on the motor shaft,
                                      #   default none (the paper): adds J_m G_r^2 to the
                                      #   joint's inertia (Pinocchio's model.armature)
    scale = 1.0                       # ? factor on L_a, R_a, K_e, K_N, or a table of
                                      #   per-field factors {L_a = 0.8, ..., G_r = 1.0}

    [plant.nominal]                   # ? the controller's model, same keys as plant.true;
                                      #   every motor value not given is the true one (before
                                      #   the true scale), then the nominal scale applies

    [disturbance]                     # ? default: none
    forces = [{joint = "base_x", amplitude = 0.1, omega = 1.0, phase = 0.0, kind = "sin"}]
                                      # generalized force amplitude [N or N m] sin/cos(omega t
                                      #   + phase) on a joint; omega [rad/s], phase [rad]

    [simulation]                      # ? without it: 10 s at the defaults below
    duration = 20.0                   # [s] (required when the table is given)
    dt_sim = 1e-4                     # ? integrator step [s], default 1e-4
    dt_control = 1e-3                 # ? motion/force loop period [s] (multiple of dt_sim)
    baumgarte_alpha = 20.0            # ? constraint stabilization [1/s], default 20
    residual_bound = 1e-3             # ? |h(q)| [m] or ||A q'|| past which the run has
                                      #   diverged, default 1e-3
    seed = 0                          # ? int >= 0, default 0: recorded in summary.json;
                                      #   seeds the [sensors] noise (a run without sensor
                                      #   noise is deterministic and ignores it)
    log_every = 10                    # ? keep every n-th integrator step, default 10
    engine = "auto"                   # ? "auto" | "compiled" | "python", default "auto"
    integrator = "ab2"                # ? "ab2" | "heun" | "euler", default "ab2"

    [sensors]                         # ? what the controller measures (both engines; see
                                      #   mobman_pin/plant/sensors.py); every channel and key is
                                      #   optional, 0 = off; default: the exact state
    [sensors.encoders]                # q: quantize(q + noise); the base pose from odometry
    location = "motor"                # ? "motor" (counts per motor revolution: step
                                      #   2 pi / (counts |G_r|) on a motor joint) or "joint"
    counts_per_rev = 4096             # ? angles' quantization 2 pi / counts [-]: 0 or a whole
                                      #   number <= 2^40
    linear_resolution = 1e-4          # ? prismatic joints' quantization [m]:
                                      #   0 or a normal float (not below 2.2e-308)
    noise_std = 0.0                   # ? [rad]
    linear_noise_std = 0.0            # ? [m]
    delay = 0                         # ? int: transport delay [control periods], shorter
                                      #   than the run and at most 100000 (every channel)
    [sensors.velocity]
    kind = "measured"                 # ? "measured" (v + noise) or "differentiated" (the
                                      #   measured encoders, differentiated, then filtered)
    noise_std = 0.0                   # ? [rad/s, m/s] (measured)
    cutoff_hz = 0.0                   # ? first-order filter [Hz] (differentiated)
    delay = 0                         # ? [control periods]
    [sensors.force]                   # clip(lowpass(lambda_h) + bias + noise, +-saturation)
    noise_std = 0.0                   # ? [N]
    bias = 0.0                        # ? [N]
    bandwidth_hz = 0.0                # ? first-order low-pass [Hz]
    saturation = 0.0                  # ? [N]
    delay = 0                         # ? [control periods]
    [sensors.current]                 # quantize(I + noise)
    noise_std = 0.0                   # ? [A]
    resolution = 0.0                  # ? [A]
    delay = 0                         # ? [control periods]
    [sensors.pose]                    # ? the base pose x, y, theta
    source = "odometry"               # ? "odometry" (from the wheel encoders) or "external"
    noise_std_xy = 0.0                # ? [m] (external)
    noise_std_theta = 0.0             # ? [rad] (external)
    [targets]                         # ? what the run is judged by (mobman simulate prints
                                      #   the run's numbers beside them); default the
                                      #   default targets, mobman_pin.results.bounds.DEFAULT_BOUNDS
    use_defaults = true               # ? keep the defaults not overridden here
    [targets.force]                   # a default bound's name overrides it key by key
    limit = 0.02                      #   (metric, limit, after [s], stat, enabled); a new
                                      #   name needs metric and limit (mobman_pin.results.bounds)

Limits of the file itself (:mod:`mobman_pin.tables`, checked before the TOML is parsed): at
most 1 MB (the environment variable ``MOBMAN_MAX_TOML_BYTES`` raises it), nesting at most 32
levels deep (tables, dotted keys, arrays, inline tables), keys of at most 1024 characters,
integers within the 64-bit range.

There is no ``dt_current`` key: the drives' current loop is continuous and its electrics are
integrated implicitly with the mechanics, so it has no period of its own (a file that sets it
gets an error saying so).
"""

from mobman_pin.scenarios.parse import load_scenario, parse_scenario
from mobman_pin.scenarios.signals import (
    Disturbance,
    DisturbanceTerm,
    ForceProfile,
    SignalSpec,
    Trajectory,
    TrajectorySample,
)
from mobman_pin.scenarios.specs import (
    ContactSpec,
    ControllerSpec,
    CoordinatesSpec,
    InitialState,
    MotorSpec,
    PlantSpec,
    RobotSpec,
    Scenario,
    SimulationSpec,
)

__all__ = [
    "ContactSpec",
    "ControllerSpec",
    "CoordinatesSpec",
    "Disturbance",
    "DisturbanceTerm",
    "ForceProfile",
    "InitialState",
    "MotorSpec",
    "PlantSpec",
    "RobotSpec",
    "Scenario",
    "SignalSpec",
    "SimulationSpec",
    "Trajectory",
    "TrajectorySample",
    "load_scenario",
    "parse_scenario",
]

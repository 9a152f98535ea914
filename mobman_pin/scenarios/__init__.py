"""Scenario files: TOML descriptions of one simulation run, parsed into frozen dataclasses.

The package has four parts: :mod:`~mobman_pin.scenarios.reader` (checked reading of TOML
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

Schema (units in brackets; "?" marks an optional key, with its default)::

    name = "paper"                    # ? str, default: the file's stem
    description = "..."               # ? str, default ""

    [robot]
    spec = "paper"                    # str: a shipped or known name ("paper", "ur5", "panda",
                                      #   "tiago", ...) or a path ending in .urdf, relative to
                                      #   the scenario file
    wheel_radius = 0.1                # ? float [m], default: the URDF's
    locked_joints = {joint = 0.0}     # ? table joint name -> value [rad or m], default {}

    [contact]
    frame = "tip"                     # str: the frame that touches the surface
    normal = [0.0, 0.0, 1.0]          # 3 floats: plane normal n in the world frame (need not
                                      #   be unit: n and offset are divided by ||n||)
    offset = 0.7                      # float [m]: the plane is n . p = offset
    point = [0.0, 0.0, 0.0]           # ? 3 floats [m]: contact point in the frame
    unilateral = false                # ? bool, default false: the surface cannot pull (the
                                      #   tool separates when lambda_h < 0 and returns with an
                                      #   inelastic impact; python engine, mobman_pin/contact.py)
    [contact.friction]                # ? friction at the contact point (python engine)
    mu = 0.0                          # ? Coulomb coefficient [-]
    viscous = 0.0                     # ? viscous coefficient [N s/m]
    v_eps = 1e-3                      # ? tanh regularization velocity [m/s] (> 0)

    [coordinates]
    independent = ["base_y", ...]     # joint names: the p independent coordinates of q
    motion = ["base_y", ...]          # joint names: the motion coordinates zeta (a subset of
                                      #   independent)
    dependent = ["arm_joint2"]        # ? joint names solved from the contact (independent
                                      #   minus motion), default [] = chosen automatically

    [trajectory.<motion joint>]       # one table per motion coordinate, in any order
    kind = "sine"                     # offset + amplitude sin(omega t + phase)
    # kind = "cosine_ramp"            # offset + amplitude (1 - cos(omega t + phase))
    # kind = "constant"               # value
    amplitude = 1.5                   # [m or rad]
    omega = 1.0                       # [rad/s]
    phase = 0.0                       # ? [rad], default 0
    offset = 0.0                      # ? [m or rad], default 0
    # value = 0.0                     # constant only [m or rad]

    [force]                           # desired contact force lambda_d [N]
    kind = "constant"                 # ? "constant" (default), "step" or "ramp"
    setpoint = 10.0                   # [N]: the value (constant) or the final value
    # initial = 0.0                   # step/ramp: value before [N]
    # time = 1.0                      # step: switching time [s]
    # start = 0.0                     # ramp: start time [s]
    # duration = 1.0                  # ramp: rise time [s]

    [initial]
    position = {base_y = 2.0, ...}    # ? joint name -> value [m or rad]; others 0, the
                                      #   dependent ones solved from the contact
    velocity = {}                     # ? joint name -> value [m/s or rad/s], default 0

    [controller]
    name = "robust"                   # str: the controller to use
    gains = {K_p = [1.0, 1.0, 1.0]}   # table str -> number or list of numbers; checked by
                                      #   the controller, not here
    options = {force_law = "..."}     # ? table str -> str, bool or number, default {}

    [plant.true]                      # ? the simulated robot
    mass_scale = 1.0                  # ? link masses x this [-]
    inertia_scale = 1.0               # ? link rotational inertias x this [-]
    link_mass_scale = {arm_joint1 = 1.2}   # ? joint name -> factor on the mass of the body
                                      #   that joint moves, after mass_scale [-], default {}
    link_inertia_scale = {}           # ? the same for rotational inertias [-], default {}
    [plant.true.motors]               # ? default: the paper's motors
    L_a = 0.005                       # ? [H], one number or one per motor
    R_a = 2.5                         # ? [Ohm]
    K_e = 0.02                        # ? [V s/rad]
    K_N = 0.1                         # ? [N m/A]
    G_r = 100.0                       # ? [-]
    v_max = 120.0                     # ? [V], default: no limit
    scale = 1.0                       # ? factor on L_a, R_a, K_e, K_N, or a table of
                                      #   per-field factors {L_a = 0.8, ..., G_r = 1.0}

    [plant.nominal]                   # ? the controller's model, same keys as plant.true;
                                      #   every motor value not given is the true one (before
                                      #   the true scale), then the nominal scale applies

    [disturbance]                     # ? default: none
    forces = [{joint = "base_x", amplitude = 0.1, omega = 1.0, phase = 0.0, kind = "sin"}]
                                      # generalized force amplitude [N or N m] sin/cos(omega t
                                      #   + phase) on a joint; omega [rad/s], phase [rad]

    [simulation]
    duration = 20.0                   # [s]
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

    [sensors]                         # ? what the controller measures (python engine; see
                                      #   mobman_pin/sensors.py); every channel and key is
                                      #   optional, 0 = off; default: the exact state
    [sensors.encoders]                # q: quantize(q + noise)
    counts_per_rev = 4096             # ? angles' quantization 2 pi / counts [-]
    linear_resolution = 1e-4          # ? lengths' (base x, y, prismatic) quantization [m]
    noise_std = 0.0                   # ? [rad]
    linear_noise_std = 0.0            # ? [m]
    delay = 0                         # ? int: transport delay [control periods]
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

There is no ``dt_current`` key: the drives' current loop is continuous and its electrics are
integrated implicitly with the mechanics, so it has no period of its own (a file that sets it
gets an error saying so).
"""

from .parse import load_scenario, parse_scenario
from .signals import (
    Disturbance,
    DisturbanceTerm,
    ForceProfile,
    SignalSpec,
    Trajectory,
    TrajectorySample,
)
from .specs import (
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

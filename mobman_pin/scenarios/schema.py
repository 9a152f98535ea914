"""Every key of a scenario file, as data: what docs/scenarios.md is generated from.

:data:`SCHEMA` maps each table (dotted; ``<coordinate>`` and ``<plant>`` stand for a name) to
its keys, each with its type, its default (``REQUIRED`` for a key that must be given) and what
it means, units in brackets. :func:`schema_markdown` writes docs/scenarios.md;
tests/test_scenario_schema.py checks that the file is what it writes and that the keys here are
exactly those the parser reads (:mod:`mobman_pin.scenarios.parse`, the bounds of
:mod:`mobman_pin.results.bounds` and the sensors of :mod:`mobman_pin.plant.sensors`).
"""

from __future__ import annotations

from typing import NamedTuple

__all__ = ["REQUIRED", "SCHEMA", "Key", "schema_markdown"]

REQUIRED = "required"


class Key(NamedTuple):
    """One key of a table."""

    type: str
    default: str
    meaning: str


_T = Key
SCHEMA: dict[str, dict[str, Key]] = {
    "": {
        "name": _T("string", "the file's stem", "the scenario's name"),
        "description": _T("string", '""', "free text"),
    },
    "robot": {
        "spec": _T("string", REQUIRED,
                   'a known robot ("paper", "ur5", "panda", "tiago"; `mobman robots`), a URDF '
                   "path ending in .urdf (relative to the scenario file), or "
                   '"example-robot-data:<path>" (a URDF under example-robot-data\'s robots/ '
                   "folder). An arm without wheels is mounted on the shipped base"),
        "wheel_radius": _T("number [m]", "the URDF's", "the wheel radius, when the wheel links "
                                                      "have no cylinder or sphere"),
        "locked_joints": _T("table joint -> number [rad or m]", "{}",
                            "joints of the URDF made fixed at these values"),
        "locked_prefixes": _T("list of strings", "[]",
                              'every moving joint whose name starts with one of these is locked '
                              '(at 0, or at its locked_joints value): a chain by its prefix, '
                              '"arm_left_"'),
        "wheel_joints": _T("two joint names [left, right]", "found by name",
                           'the drive wheels, when their names lack "wheel"'),
        "srdf": _T("string (path)", "the SRDF beside the URDF",
                   "an SRDF whose disabled collision pairs the start-pose check leaves out"),
    },
    "contact": {
        "frame": _T("string", REQUIRED, "the frame that touches the surface"),
        "normal": _T("3 numbers", REQUIRED, "the plane normal n in the world (need not be unit)"),
        "offset": _T("number [m]", REQUIRED, "the plane is n . p = offset (divided by |n|)"),
        "point": _T("3 numbers [m]", "[0, 0, 0]", "the contact point in the frame"),
        "unilateral": _T("bool", "false", "the surface cannot pull: the tool may separate"),
        "friction": _T("table", "none", "Coulomb and viscous friction at the contact point"),
    },
    "contact.friction": {
        "mu": _T("number >= 0 [-]", "0", "Coulomb coefficient"),
        "viscous": _T("number >= 0 [N s/m]", "0", "viscous coefficient"),
        "v_eps": _T("number > 0 [m/s]", "1e-3", "tanh regularization velocity"),
    },
    "coordinates": {
        "independent": _T("joint names", "chosen at the start pose",
                          "the p independent coordinates (all but one base translation and the "
                          "wheels)"),
        "motion": _T("joint names", REQUIRED + " with independent",
                     "the motion coordinates zeta: independent less dependent, in order"),
        "dependent": _T("joint names", "chosen at the start pose",
                        "solved from the contact (the arm joint moving the contact most along "
                        "the normal)"),
        "max_condition": _T("number >= 10", "1e3",
                            "a partition block's largest condition number along the run"),
    },
    "trajectory": {
        "<coordinate>": _T("table", "hold the start value",
                           "the desired signal of one coordinate. Without [coordinates] any "
                           "coordinate may be named (the partition is then chosen with it "
                           "moving); a motion coordinate left out holds its start value"),
    },
    "trajectory.<coordinate>": {
        "kind": _T('"move" | "sine" | "cosine_ramp" | "constant"', REQUIRED,
                   "move: offset + by s((t - start) / duration), s the quintic rest-to-rest "
                   "profile; sine: offset + amplitude e(t) sin(omega t + phase); cosine_ramp: "
                   "offset + amplitude (1 - cos(omega t + phase)); constant: value"),
        "by": _T("number [m or rad]", REQUIRED + " (move)", "the displacement of a move"),
        "duration": _T("number > 0 [s]", REQUIRED + " (move)", "the duration of a move"),
        "start": _T("number >= 0 [s]", "0", "the start time of a move"),
        "amplitude": _T("number [m or rad]", REQUIRED + " (sine, cosine_ramp)", "amplitude"),
        "omega": _T("number [rad/s]", REQUIRED + " (sine, cosine_ramp)", "angular frequency"),
        "phase": _T("number [rad]", "0", "phase"),
        "offset": _T("number [m or rad]", "0 (sine, cosine_ramp); the start value (move)",
                     "offset"),
        "value": _T("number [m or rad]", "the start value", "the value of a constant"),
        "ramp": _T("number >= 0 [s]", "none",
                   "sine: the amplitude rises over this time (quintic), so the signal starts "
                   "at rest; 0 keeps the velocity step at t = 0 on purpose (no warning)"),
    },
    "force": {
        "kind": _T('"constant" | "step" | "ramp"', '"constant"', "the desired force's shape"),
        "setpoint": _T("number >= 0 [N]", REQUIRED, "the value, or the final value"),
        "initial": _T("number >= 0 [N]", "0", "step, ramp: the value before"),
        "time": _T("number >= 0 [s]", REQUIRED + " (step)", "step: the switching time"),
        "start": _T("number >= 0 [s]", "0", "ramp: the start time"),
        "duration": _T("number > 0 [s]", REQUIRED + " (ramp)", "ramp: the rise time"),
    },
    "initial": {
        "position": _T("table joint -> number [m or rad]", "{}",
                       "joint values (held by the inverse kinematics with pose = auto)"),
        "velocity": _T("table joint -> number [m/s or rad/s]", "{}",
                       "initial rates of motion coordinates"),
        "pose": _T('"joints" | "auto"', '"auto" without [initial] or with a task key, '
                                        'else "joints"',
                   "auto: the arm joints by inverse kinematics (mobman_pin/robot/startpose.py)"),
        "base": _T("3 numbers [m, m, rad]", "[0, 0, 0]", "auto: the base pose"),
        "contact_point": _T("3 numbers [m]", "ahead of the arm",
                            "auto: the desired world contact point (projected on the plane)"),
        "approach": _T("3 numbers", "-normal (6 free joints or more)",
                       "auto: the world direction of the tool axis"),
        "tool_axis": _T('"auto" | "x" | "y" | "z" (signed) | 3 numbers', '"auto"',
                        "auto: the frame axis that points along approach"),
        "allow_collisions": _T("list of [link, link] pairs", "[]",
                               "auto: pairs that may touch, on top of the SRDF's disabled pairs"),
    },
    "controller": {
        "name": _T("string", '"robust"',
                   'a shipped controller, "package.module:Class", "file.py:Class" or an entry '
                   "point"),
        "gains": _T('table or "auto"', '"auto" without [controller]',
                    'gain -> number, list or "auto" (sized from the model); checked by the '
                    "controller"),
        "options": _T("table string -> string, bool or number", "{}", "controller options"),
        "auto": _T("table", "{}", "the settings of the automatic gains"),
        "update_limit_s": _T("number > 0 [s]", "none", "the longest wall time of one update"),
        "allow_outside": _T("bool", "false",
                            "a controller file may lie outside the scenario's folder"),
    },
    "controller.auto": {
        "bandwidth": _T("number > 0 [rad/s]", "the fastest mode at a quarter of its limit",
                        "the motion loops' natural frequency"),
        "damping": _T("number > 0 [-]", "1", "the motion loops' damping ratio"),
        "fastest_mode": _T("number > 0 [1/s]", "0.5 / dt_control",
                           "the limit on max eig(M_L^-1 K)"),
        "contact_stiffness": _T("number > 0 [N/m]", "rigid", "a compliant contact's stiffness"),
    },
    "plant.<plant>": {
        "mass_scale": _T("number > 0 [-]", "1", "every link mass x this"),
        "inertia_scale": _T("number > 0 [-]", "1", "every link rotational inertia x this"),
        "link_mass_scale": _T("table joint -> number > 0 [-]", "{}",
                              "the mass of the body a joint moves x this"),
        "link_inertia_scale": _T("table joint -> number > 0 [-]", "{}",
                                 "that body's rotational inertia x this"),
        "motors": _T("table", "sized from the URDF (the paper's motor for the paper's robot)",
                     "the drives"),
    },
    "plant.<plant>.motors": {
        "sizing": _T('"auto" | "urdf" | "paper"', '"auto"',
                     "urdf: each drive sized from the URDF's effort and velocity limits "
                     "(docs/new-robot.md, mobman_pin/plant/sizing.py), values given replace "
                     "the sized ones; paper: the paper's motor and the values given; auto: "
                     "paper for the paper's robot or when a value L_a, R_a, K_e, K_N or G_r is "
                     "given, else urdf"),
        "supply": _T("number > 0 [V]", "48", "the sized drives' supply voltage (their v_max)"),
        "L_a": _T("number or list [H]", "sized, or 0.005 (paper)", "armature inductance"),
        "R_a": _T("number or list [Ohm]", "sized, or 2.5 (paper)", "armature resistance"),
        "K_e": _T("number or list [V s/rad]", "sized, or 0.02 (paper)", "back-EMF constant"),
        "K_N": _T("number or list [N m/A]", "sized, or 0.01 (paper)", "torque constant"),
        "G_r": _T("number or list [-]", "sized, or 100 (paper)", "gear ratio"),
        "v_max": _T("number or list [V]", "the supply (sized), none (paper)", "supply limit"),
        "J_m": _T("number or list >= 0 [kg m^2]", "sized, or none (paper)",
                  "rotor inertia on the motor shaft: adds J_m G_r^2 to the joint"),
        "scale": _T("number, or table of per-field factors", "none",
                    "a factor on L_a, R_a, K_e, K_N (or {L_a = .., G_r = ..})"),
    },
    "plant.<plant>.motors.scale": {
        "L_a": _T("number or list > 0 [-]", "1", "factor on L_a"),
        "R_a": _T("number or list > 0 [-]", "1", "factor on R_a"),
        "K_e": _T("number or list > 0 [-]", "1", "factor on K_e"),
        "K_N": _T("number or list > 0 [-]", "1", "factor on K_N"),
        "G_r": _T("number or list > 0 [-]", "1", "factor on G_r"),
    },
    "disturbance": {
        "forces": _T("list of tables", "[]", "generalized forces on joints"),
    },
    "disturbance.forces[]": {
        "joint": _T("string", REQUIRED, "the joint it acts on"),
        "amplitude": _T("number [N or N m]", REQUIRED, "amplitude"),
        "omega": _T("number [rad/s]", "1", "angular frequency"),
        "phase": _T("number [rad]", "0", "phase"),
        "kind": _T('"sin" | "cos"', '"sin"', "amplitude sin (or cos) (omega t + phase)"),
    },
    "simulation": {
        "duration": _T("number > 0 [s]", "10 without [simulation]; required in it",
                       "the simulated time"),
        "dt_sim": _T("number > 0 [s]", "1e-4", "the integrator step"),
        "dt_control": _T("number > 0 [s]", "1e-3", "the motion/force loop period (a multiple "
                                                    "of dt_sim)"),
        "baumgarte_alpha": _T("number >= 0 [1/s]", "20", "constraint stabilization rate"),
        "residual_bound": _T("number > 0 [m, m/s]", "1e-3",
                             "the constraint residual past which the run has diverged"),
        "seed": _T("integer >= 0", "0", "seeds the [sensors] noise"),
        "log_every": _T("integer >= 1", "10", "keep every n-th integrator step"),
        "engine": _T('"auto" | "compiled" | "python"', '"auto"', "the simulation engine"),
        "integrator": _T('"ab2" | "heun" | "euler"', '"ab2"', "the integrator"),
        "dt_current": _T("(removed)", "-", "an error: the current loop is continuous"),
    },
    "targets": {
        "use_defaults": _T("bool", "true", "keep the default bounds not overridden here"),
        "<bound>": _T("table", "the default bounds",
                      "a bound: a default's name overrides it key by key; a new name needs "
                      "metric and limit"),
    },
    "targets.<bound>": {
        "metric": _T("string", REQUIRED + " (new bound)", "what is measured "
                                                          "(mobman_pin/results/bounds.py)"),
        "limit": _T("number > 0", REQUIRED + " (new bound)", "the statistic must stay below it"),
        "after": _T("number >= 0 [s]", "0", "the window's start"),
        "stat": _T('"max" | "final" | "rms"', '"max"', "the statistic over the window"),
        "enabled": _T("bool", "true", "false drops the bound"),
    },
    "sensors": {
        "<channel>": _T("table", "exact", 'encoders (location "motor" | "joint"), velocity, '
                                          'force, current, pose (source "odometry" | '
                                          '"external") (mobman_pin/plant/sensors.py)'),
    },
}


def schema_markdown() -> str:
    """docs/scenarios.md: every table and key of :data:`SCHEMA`, one table per section."""
    out = [
        "# Scenario files: every key",
        "",
        "<!-- generated by mobman_pin.scenarios.schema.schema_markdown(); "
        "tests/test_scenario_schema.py checks it against the parser -->",
        "",
        "A scenario is a TOML file (`mobman simulate FILE`). Only `[robot] spec`, `[contact]` "
        "(frame, normal, offset) and `[force] setpoint` are required; everything else has the "
        "default given here, most of them found from the model (docs/new-robot.md). An unknown "
        "key, a value of the wrong type or out of range is an error naming the dotted key. "
        "Tables may be written inline at the top (`force = { setpoint = 10.0 }`). The sensor "
        "channels' keys are in mobman_pin/plant/sensors.py.",
        "",
    ]
    for section, keys in SCHEMA.items():
        out.append(f"## `[{section}]`" if section else "## top level")
        out.append("")
        out.append("| key | type | default | meaning |")
        out.append("|---|---|---|---|")
        for k, v in keys.items():
            cells = [f"`{k}`", v.type, v.default, v.meaning]
            out.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
        out.append("")
    return "\n".join(out)

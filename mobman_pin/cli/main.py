"""The ``mobman`` command line.

Subcommands::

    mobman                         describe the paper's robot
    mobman describe [ROBOT]        describe a robot (a name or a URDF path)
    mobman robots                  list the robot names load_robot accepts
    mobman compose ROBOT --out F   write the composed robot as one URDF file
    mobman scenarios               list the shipped scenarios and their folder
    mobman simulate S.toml --out D run a scenario (a file or a shipped name), write its run folder
    mobman replay RUN --out F.html write the browser replay of a run folder
    mobman reproduce [--out D]     the paper end to end: runs, figures, table, replays
    mobman campaign C.toml --out D a robustness campaign on Dask (Monte Carlo and sweeps)

Exit codes: 0 success, 1 a :class:`~mobman_pin.exceptions.MobmanError` (printed as
``error: <message>`` on stderr, no traceback), 2 bad command-line arguments.

Each subcommand is one ``_add_<name>(subparsers)`` function that registers its parser and sets
``func`` (a callable ``args -> int``); :data:`SUBCOMMANDS` lists them in the order of ``--help``.

Start-up: this module imports only the standard library; each subcommand imports what it needs
when it runs, so ``mobman --help`` loads no numerical library. ``simulate`` and ``reproduce``
run the BLAS single-threaded (:func:`single_threaded_blas`).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mobman_pin.exceptions import MobmanError, ResultsError, SimulationDivergedError

if TYPE_CHECKING:
    from mobman_pin.robot import Robot

    Subparsers = argparse._SubParsersAction[argparse.ArgumentParser]
else:
    Subparsers = Any

__all__ = ["SUBCOMMANDS", "build_parser", "main", "single_threaded_blas"]

_default_showwarning = warnings.showwarning

DEFAULT_ROBOT = "paper"

# one line per name of mobman_pin.robot.robot_names()
_ROBOT_LINES = {
    "paper": "the paper's robot: 2-DOF arm on a differential-drive base (shipped URDF)",
    "diff_base": "the bare differential-drive base that arms are mounted on (shipped URDF)",
    "ur5": "UR5 arm from example-robot-data, mounted on the shipped base",
    "panda": "Franka Panda arm from example-robot-data (fingers locked), on the shipped base",
    "tiago": "PAL TIAGo from example-robot-data with its own wheels (head, hand locked)",
}


# ---------------------------------------------------------------------------------- helpers

#: Environment variables that fix the thread count of OpenBLAS (numpy's and scipy's wheels),
#: OpenMP and MKL; read once, when the library loads.
BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def single_threaded_blas() -> bool:
    """Makes the BLAS libraries run on one thread, if numpy is not loaded yet.

    The simulation multiplies and factors small matrices (at most a few tens of rows) tens of
    thousands of times; a threaded BLAS spends more time waking and synchronizing its threads
    than computing, and its threads spin on the cores the other processes need. The thread
    counts are read from the environment when the libraries load, so this sets them (unless
    the user has) before numpy is first imported. It returns False, changing nothing, when
    numpy is already loaded (``main`` called from a program that imported it).

    Returns:
        Whether the settings were applied.
    """
    if "numpy" in sys.modules:
        return False
    for name in BLAS_THREAD_VARIABLES:
        os.environ.setdefault(name, "1")
    return True


def _number_arg(kind: type, minimum: float, strict: bool) -> Callable[[str], Any]:
    """An argparse type: a number of ``kind`` (int or float) above ``minimum`` (or at it)."""
    what = "an integer" if kind is int else "a number"
    sign = ">" if strict else ">="

    def parse(text: str) -> Any:
        try:
            x = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not {what}: {text!r}") from None
        if not (x > minimum if strict else x >= minimum):
            raise argparse.ArgumentTypeError(f"must be {sign} {minimum:g}, got {text}")
        return x

    return parse


_positive_float = _number_arg(float, 0.0, strict=True)
_positive_int = _number_arg(int, 1, strict=False)
_nonnegative_float = _number_arg(float, 0.0, strict=False)


def _load(spec: str) -> Robot:
    from mobman_pin.robot import load_robot

    return load_robot(spec)


# ------------------------------------------------------------------------------ subcommands


def _load_with(args: argparse.Namespace) -> Robot:
    """The robot ``args.robot`` names, with --lock NAME=VALUE and --wheels LEFT RIGHT.

    A run folder: the robot it recorded (:func:`~mobman_pin.results.rundir.load_run_robot`); a
    scenario file (.toml): its robot (:func:`~mobman_pin.robot.chains.load_scenario_robot`:
    its locks, prefixes and wheels, its URDF path relative to its folder) with the options on
    top; else a robot name or a URDF path.
    """
    from mobman_pin.robot.chains import parse_locks

    locks = parse_locks(getattr(args, "lock", None) or [])
    wheels = getattr(args, "wheels", None)
    strict = bool(getattr(args, "strict", False))
    where = Path(args.robot)
    if where.is_dir():
        from mobman_pin.results.files import SUMMARY_FILE
        from mobman_pin.results.rundir import load_run_robot

        if not (where / SUMMARY_FILE).is_file():
            raise ResultsError(str(where), f"a folder without {SUMMARY_FILE} is not a run "
                                           f"folder; give a robot name, a URDF file, a "
                                           f"scenario file or a run folder")
        if locks or wheels:
            raise ResultsError(str(where), "--lock and --wheels do not apply to a run folder: "
                                           "its robot is the one the run recorded")
        return load_run_robot(where)
    if str(args.robot).endswith(".toml"):
        from mobman_pin.robot.chains import load_scenario_robot
        from mobman_pin.scenarios import load_scenario

        return load_scenario_robot(load_scenario(where), locked=locks, wheel_joints=wheels,
                                   strict=strict)
    from mobman_pin.robot import load_robot

    return load_robot(args.robot, locked=locks or None, wheel_joints=tuple(wheels) if wheels
                      else None, strict=strict)


def _cmd_describe(args: argparse.Namespace) -> int:
    from mobman_pin.cli.describe import describe_robot, describe_scenario, format_description
    from mobman_pin.robot.chains import chains_message

    if str(args.robot).endswith(".toml") and not Path(args.robot).is_dir():
        # a scenario: its robot, motors, rate and gains
        robot, d = describe_scenario(args.robot, locked=getattr(args, "lock", None) or [],
                                     wheels=getattr(args, "wheels", None))
    else:  # a robot name, a URDF file or a run folder (the robot it recorded)
        robot = _load_with(args)
        d = describe_robot(robot)
    if args.json:
        print(json.dumps(d, indent=1))
        return 0
    print(robot.describe())
    print(format_description(d))
    if len(d["chains"]) > 1:
        print(chains_message(robot, robot.ee_frame))
    return 0


def _lock_arg(text: str) -> str:
    name, eq, val = text.partition("=")
    try:
        float(val)
    except ValueError:
        eq = ""
    if not eq or not name.strip():
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE (a joint and its value in rad or "
                                         f"m, e.g. head_1_joint=0), got {text!r}")
    return text


def _add_lock_wheels(p: argparse.ArgumentParser) -> None:
    p.add_argument("--lock", action="append", metavar="NAME=VALUE", type=_lock_arg,
                   help="lock a joint at a value [rad or m] (repeat for more joints)")
    p.add_argument("--wheels", nargs=2, metavar=("LEFT", "RIGHT"),
                   help="the two wheel joints, when their names lack 'wheel'")


def _add_describe(sub: Subparsers) -> None:
    p = sub.add_parser("describe", help="print a robot's joints, wheels, motors and mass",
                       description="Load a robot and print its description: the order of q, "
                                   "the wheels, the motors, the mass and the end-effector frame.")
    p.add_argument("robot", nargs="?", default=DEFAULT_ROBOT,
                   help=f"a robot name (see `mobman robots`), a URDF path, a scenario "
                        f"file (its robot, motors and rate; the gains sized for it), or a "
                        f"run folder (the robot it recorded) (default {DEFAULT_ROBOT!r})")
    _add_lock_wheels(p)
    p.add_argument("--json", action="store_true", help="print the description as JSON")
    p.add_argument("--strict", action="store_true",
                   help="make the URDF's warnings (inertias that are not physically valid) errors")
    p.set_defaults(func=_cmd_describe)


def _cmd_robots(args: argparse.Namespace) -> int:
    from mobman_pin.robot import robot_names

    names = robot_names()
    w = max(len(n) for n in names)
    print("robots by name:")
    for n in names:
        print(f"  {n:<{w}}  {_ROBOT_LINES.get(n, '')}".rstrip())
    print("or pass the path of a URDF file: a whole mobile robot (with wheel joints), an arm "
          "(mounted on the shipped base), or a file written by `mobman compose`, e.g.\n"
          "  mobman describe path/to/robot.urdf")
    return 0


def _add_robots(sub: Subparsers) -> None:
    p = sub.add_parser("robots", help="list the robot names that can be loaded",
                       description="List the robot names load_robot accepts, and how to pass "
                                   "a URDF file instead.")
    p.set_defaults(func=_cmd_robots)


def _compose_marker(spec: str) -> str:
    """The comment that marks a URDF written by ``mobman compose``.

    ``--`` may not appear in an XML comment, so any in its text (``spec`` included) is
    written ``- -``.
    """
    from mobman_pin.results.checks import COMPOSE_MARKER

    try:
        from importlib.metadata import version

        who = f"mobman-pin {version('mobman-pin')}"
    except Exception:  # pragma: no cover - not installed as a distribution
        who = "mobman-pin"
    inner = f"{COMPOSE_MARKER[4:]} ({who}) from {spec}; mobman compose may replace this file "
    return "<!--" + inner.replace("--", "- -") + "-->"


def _marked_urdf(xml: str, marker: str) -> str:
    """The URDF text with ``marker`` after its XML declaration (a previous marker removed)."""
    import re

    from mobman_pin.results.checks import COMPOSE_MARKER

    xml = re.sub(re.escape(COMPOSE_MARKER) + r".*?-->\n?", "", xml, count=1, flags=re.S)
    m = re.match(r"\s*<\?xml[^>]*\?>", xml)
    at = m.end() if m else 0
    return xml[:at] + ("\n" if at else "") + marker + "\n" + xml[at:].lstrip("\n")


def _cmd_compose(args: argparse.Namespace) -> int:
    from mobman_pin.io import atomic_write_text, through_links
    from mobman_pin.results.checks import check_output
    from mobman_pin.robot.chains import chains_message, motor_chains

    spec = Path(args.robot)
    inputs: list[tuple[Path | None, str]] = [
        (spec if spec.is_file() else None,
         "the scenario being composed" if spec.suffix == ".toml" else "the URDF being composed")]
    if spec.suffix == ".toml" and spec.is_file():  # and the scenario's URDF
        from mobman_pin.scenarios import load_scenario

        urdf_path = load_scenario(spec).robot.urdf_path
        inputs.append((Path(urdf_path) if urdf_path else None, "the scenario's URDF"))
    out = check_output(args.out, "compose", inputs=inputs)  # before loading it
    robot = _load_with(args)
    # robot.to_urdf's text, written beside --out (so that any path in it fits there; beside
    # what a symbolic link --out points to, which is written), marked
    out = through_links(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.compose-{os.getpid()}.tmp")
    try:
        xml = robot.to_urdf(tmp).read_text(encoding="utf-8")
    finally:
        tmp.unlink(missing_ok=True)
    path = atomic_write_text(args.out, _marked_urdf(xml, _compose_marker(str(args.robot))))
    print(f"wrote {robot.name} (nq = {robot.nq}) as one URDF: {path}")
    if len(motor_chains(robot)) > 1:
        print(chains_message(robot, robot.ee_frame))
    return 0


def _add_compose(sub: Subparsers) -> None:
    p = sub.add_parser("compose", help="write a composed robot (arm on base) as one URDF file",
                       description="Load a robot (an arm is mounted on the shipped base) and "
                                   "write it as one URDF file with the planar root joints; the "
                                   "file loads back with `mobman describe FILE`.")
    p.add_argument("robot", help="a robot name (see `mobman robots`), a URDF path, a "
                                 "scenario file (its robot, locks and wheels) or a run folder "
                                 "(the robot it recorded)")
    p.add_argument("--out", required=True, metavar="FILE.urdf",
                   help="the URDF file to write: a new path, or a file compose wrote before "
                        "(any other file is refused)")
    _add_lock_wheels(p)
    p.set_defaults(func=_cmd_compose)


def _fmt(x: float | None, spec: str = ".4g") -> str:
    return "n/a" if x is None else format(x, spec)


def _scenario_file(spec: str) -> str:
    """A scenario argument: a path as given, or the name of a shipped scenario (``paper``)."""
    if Path(spec).exists() or spec.endswith(".toml") or "/" in spec:
        return spec
    from mobman_pin.resources import scenario_path

    return str(scenario_path(spec))


def _cmd_simulate(args: argparse.Namespace) -> int:
    single_threaded_blas()
    from mobman_pin.exceptions import strict
    from mobman_pin.results.checks import check_out_dir

    scenario = _scenario_file(args.scenario)
    # before anything is loaded or run: new, empty or a previous run, and not over the scenario
    check_out_dir(args.out, inputs=[(scenario if Path(scenario).is_file() else None,
                                     "the scenario you are running")])
    from mobman_pin.scenarios import load_scenario

    sc = load_scenario(scenario)
    with strict(args.strict):
        return _simulate(args, sc)


def _simulate(args: argparse.Namespace, sc: Any) -> int:
    """``mobman simulate`` after the checks of its arguments and the scenario."""
    from mobman_pin.exceptions import RunInterruptedError
    from mobman_pin.scenarios.runner import run_scenario
    from mobman_pin.sim.faults import check_interrupt

    check_interrupt()
    if args.controller is not None:  # an unknown name fails here, before anything is built
        from mobman_pin.scenarios.controller_loader import resolve_controller

        resolve_controller(args.controller, Path(sc.path).parent if sc.path else None,
                           allow_outside=sc.controller.allow_outside)
    try:
        # by name: built once the scenario's automatic gains (gains = "auto") are sized
        res, summary, path = run_scenario(sc, args.out, controller=args.controller,
                                          progress=not args.quiet, duration=args.duration,
                                          engine=args.engine, integrator=args.integrator)
    except RunInterruptedError as e:
        print(f"interrupted (Ctrl-C) at t = {e.time:.6g} s; the data up to then is in "
              f"{e.saved_to or args.out} (summary.json: \"interrupted\": true)", file=sys.stderr)
        return 130
    except SimulationDivergedError as e:
        where = str(e.saved_to or args.out)
        print(f"error: {e}", file=sys.stderr)
        if where not in str(e):
            print(f"error: the simulation stopped at t = {e.time:.6g} s ({e.signal}); the data "
                  f"up to then is in {where}", file=sys.stderr)
        _print_notes(e)  # the joint limits it passed, folded into one line
        return 1
    fin = summary["final"]
    print(f"scenario {sc.name}: robot {summary.get('robot')}, controller "
          f"{summary.get('controller')}, {summary['duration_s']:.6g} s simulated in "
          f"{summary['info'].get('wall_time_s', float('nan')):.3g} s "
          f"({summary['info'].get('engine')} engine)")
    print(f"  final tracking error |zeta - zeta_d|: {_fmt(fin['tracking_error'])} [m, rad] "
          f"(at the last logged instant)")
    print(f"  final force error |lambda_h - lambda_d|: {_fmt(fin['force_error_N'])} N")
    after = summary.get("max_after_1s") or {}
    if after.get("current_error_A") is not None:
        print(f"  current tracking error |I - I_ref(t-)|: max {_fmt(after['current_error_A'])} A "
              f"over t >= 1 s; the held reference's own move in a control period (the lag, "
              f"not a tracking error): max {_fmt(after.get('current_lag_A'))} A")
    pk = summary["peak"]
    sub = pk.get("voltage_substep_V")
    print(f"  peak voltage: {_fmt(pk['voltage_V'])} V (step means, over every step)"
          + (f"; {_fmt(sub)} V at an electrical substep" if sub is not None else ""))
    if summary.get("auto"):
        from mobman_pin.scenarios.auto import format_auto

        print(format_auto(summary["auto"]))
    n_sat = summary["info"].get("saturated_steps", 0)
    if n_sat:
        print(f"  warning: the motor voltages saturated at the supply limit in {n_sat} "
              f"integration steps (logged as 'saturated' in trajectory.npz)")
    print(f"  run folder: {path}")
    _print_targets(res, sc, summary["duration_s"])
    print(f"next: {_mobman()} replay {path} --out {Path(path) / 'replay.html'}")
    return 0


def _mobman() -> str:
    """How to call this command again, for the hints it prints.

    ``mobman`` when that is on PATH (or not known), else the path it was called by
    (``.venv/bin/mobman`` outside the venv).
    """
    import shutil

    argv0 = sys.argv[0] if sys.argv else ""
    if Path(argv0).name != "mobman":
        return "mobman"
    on_path = shutil.which("mobman")
    same = on_path is not None and Path(on_path).resolve() == Path(argv0).resolve()
    return "mobman" if same else argv0


def _print_targets(res: Any, sc: Any, duration: float) -> None:
    """Prints the run's key numbers beside its scenario's targets.

    The targets are the scenario's ``[targets]``, by default the acceptance bounds
    (:mod:`mobman_pin.results.targets`); ``duration`` is the run's duration [s].
    """
    from mobman_pin.results.bounds import ACCEPTANCE_BOUNDS
    from mobman_pin.results.targets import evaluate_targets, format_targets

    if sc.targets == ACCEPTANCE_BOUNDS:
        whose = ("the acceptance bounds: task tolerances, each with its reason in "
                 "docs/acceptance.md; the paper states no numbers" if sc.name == "paper" else
                 "the acceptance bounds, reasoned for the paper's task in docs/acceptance.md; "
                 "this scenario sets no [targets] of its own")
    else:
        whose = f"scenario {sc.name}'s [targets]"
    print(f"targets ({whose}):")
    for line in format_targets(evaluate_targets(res, sc.targets), ascii_only=True,
                               duration=duration):
        print(f"  {line}")


def _add_simulate(sub: Subparsers) -> None:
    p = sub.add_parser("simulate", help="run a scenario file and write its run folder",
                       description="Simulate a scenario (TOML) and write the run folder: "
                                   "trajectory.npz, summary.json and the scenario copy.")
    p.add_argument("scenario", metavar="SCENARIO.toml",
                   help="the scenario file, or the name of a shipped scenario (paper, ur5, "
                        "panda, tiago: see `mobman scenarios`)")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="the run folder to write: a new or empty folder, or a previous run "
                        "(replaced as a whole; any other folder is refused)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--duration", type=_positive_float, metavar="S",
                   help="override the scenario's duration [s]")
    p.add_argument("--controller", metavar="NAME",
                   help="override the scenario's controller (e.g. pd), built with the "
                        "scenario's gains")
    p.add_argument("--engine", choices=("auto", "compiled", "python"), default=None,
                   help="override the scenario's [simulation] engine: auto (the compiled one "
                        "when it implements every part, default), compiled, python")
    p.add_argument("--integrator", choices=("heun", "euler", "ab2"), default=None,
                   help="override the scenario's [simulation] integrator")
    p.add_argument("--strict", action="store_true",
                   help="make warnings errors (exit 1): a URDF inertia that is not physically "
                        "valid, a joint limit passed, a tracking or force error that drifted")
    p.set_defaults(func=_cmd_simulate)


def _cmd_schema(args: argparse.Namespace) -> int:
    from pathlib import Path

    # the shipped files (mobman_pin.scenarios.schema.SCHEMA_FILE, with --campaign
    # mobman_pin.campaigns.model.SCHEMA_FILE), read without importing the models
    package = Path(__file__).resolve().parents[1]
    here = (package / "campaigns" / "campaign.schema.json" if args.campaign else
            package / "scenarios" / "scenario.schema.json")
    sys.stdout.write(here.read_text(encoding="utf-8"))
    return 0


def _add_schema(sub: Subparsers) -> None:
    p = sub.add_parser("schema", help="print the JSON Schema of scenario files (for editors)",
                       description="Print the JSON Schema of scenario files (or with --campaign "
                                   "of campaign files). Point an editor at it with a first line "
                                   "'#:schema ./scenario.schema.json' in the TOML file (Taplo, "
                                   "Even Better TOML); docs/scenarios.md says more.")
    p.add_argument("--campaign", action="store_true", help="the campaign files' schema instead")
    p.set_defaults(func=_cmd_schema)


def _cmd_scenarios(args: argparse.Namespace) -> int:
    from mobman_pin.resources import scenario_dir, scenario_names

    print(f"shipped scenarios (in {scenario_dir()}):")
    for n in scenario_names():
        print(f"  {n}")
    print("run one with `mobman simulate NAME --out DIR`; copy its file to change it")
    return 0


def _add_scenarios(sub: Subparsers) -> None:
    p = sub.add_parser("scenarios", help="list the shipped scenarios and where they are",
                       description="List the scenario files shipped with mobman-pin and the "
                                   "folder that holds them.")
    p.set_defaults(func=_cmd_scenarios)


def _cmd_replay(args: argparse.Namespace) -> int:
    from mobman_pin.replay import replay_run
    from mobman_pin.results.checks import check_replay_out

    run_dir = Path(args.run_dir)
    if not run_dir.is_dir():
        raise ResultsError(str(run_dir), "no such run folder")
    check_replay_out(args.out, run_dir)  # before the run is read: not over its files
    from mobman_pin.results.rundir import load_run_robot

    robot = load_run_robot(run_dir)  # rebuilt from the run's record, checked against it
    path = replay_run(run_dir, args.out, robot, fps=args.fps, start=args.start,
                      wheels=args.wheels)
    print(f"wrote the replay of {run_dir} ({path.stat().st_size / 1e6:.3g} MB): {path}")
    print("open it in a browser (one self-contained HTML file, no network needed): play/pause, "
          "time slider, speed and loop at the bottom; space plays, arrow keys step")
    return 0


def _add_replay(sub: Subparsers) -> None:
    from mobman_pin.replay import DEFAULT_FPS

    p = sub.add_parser("replay", help="write the browser replay (HTML) of a run folder",
                       description="Write a self-contained HTML page that animates a run "
                                   "folder's robot motion, contact force and base path.")
    p.add_argument("run_dir", metavar="RUN_DIR", help="a run folder written by `mobman simulate`")
    p.add_argument("--out", required=True, metavar="FILE.html",
                   help="the HTML file to write: a new path, or a previous replay (any other "
                        "file, and the run's own files, are refused)")
    p.add_argument("--fps", type=_positive_float, default=DEFAULT_FPS, metavar="N",
                   help=f"frames per second (default {DEFAULT_FPS:g})")
    p.add_argument("--start", choices=("loop", "paused", "once"), default="loop",
                   help="how the page starts: play in a loop (default), paused at t = 0, or "
                        "play once")
    p.add_argument("--wheels", choices=("auto", "solid", "translucent"), default="auto",
                   help="draw the wheels translucent (auto: when their radius is 0.3 m or "
                        "more, as the paper robot's 1 m wheels, which hide the arm)")
    p.set_defaults(func=_cmd_replay)


def _cmd_reproduce(args: argparse.Namespace) -> int:
    single_threaded_blas()
    from mobman_pin.extras import require

    if not args.no_figures:
        require("figures", what="mobman reproduce (Figures 2-10)",
                hints={"figures": "or pass --no-figures"})  # before any run
    from mobman_pin.cli.reproduce import reproduce

    reproduce(args.out, args.controllers, duration=args.duration, progress=not args.quiet,
              replay=not args.no_replay, figures=not args.no_figures)
    return 0


def _add_reproduce(sub: Subparsers) -> None:
    p = sub.add_parser("reproduce", help="reproduce the paper: robust and non-robust runs, "
                       "Figures 2-9, residuals, summary table, replays",
                       description="Run the paper scenario with each controller and write "
                       "<out>/<controller>/ run folders (with replay.html), <out>/figures/*.png "
                       "and <out>/summary.md.")
    p.add_argument("--out", default="results/paper",
                   help="output folder (default results/paper): a new or empty folder, or one "
                        "reproduce wrote before (any other folder is refused)")
    p.add_argument("--controllers", nargs="+", default=["robust", "nonrobust"],
                   help="controllers to run (default: robust nonrobust)")
    p.add_argument("--duration", type=_positive_float, default=None,
                   help="override the scenario's duration [s]")
    p.add_argument("--no-replay", action="store_true", help="skip the replay HTML files")
    p.add_argument("--no-figures", action="store_true",
                   help="skip the figures (they need the 'figures' extra: matplotlib)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=_cmd_reproduce)


def _cmd_campaign(args: argparse.Namespace) -> int:
    from mobman_pin.campaigns.spec import load_campaign

    campaign = load_campaign(args.campaign)
    if args.dry_run:
        campaign.check()
        print(f"campaign {campaign.name}: {campaign.n_runs} runs = {campaign.n_samples} samples "
              f"({campaign.samples} draws x {campaign.grid_size} grid point"
              f"{'s' if campaign.grid_size != 1 else ''}) x "
              f"{len(campaign.controllers)} controllers ({', '.join(campaign.controllers)}); "
              f"{_checked_samples(campaign)}")
        for p in campaign.parameters:
            print(f"  {p.path}: {p.distribution.to_dict()}")
        for b in campaign.bounds:
            why = f" ({b.reason})" if b.reason else " (set by the campaign file)"
            print(f"  bound {b.name}: {b.describe()}{why}")
        return 0
    if args.out is None:
        print("error: mobman campaign: --out DIR is required (except with --dry-run)",
              file=sys.stderr)
        return 2
    from mobman_pin.extras import require

    # running needs Dask, pyarrow and pandas; the report's figures matplotlib (--dry-run: none)
    require(("campaigns", "figures") if not args.no_report else "campaigns",
            what="mobman campaign",
            hints={"figures": "or pass --no-report (no summary.md and figures)"})
    from mobman_pin.campaigns.run import run_campaign

    try:
        res = run_campaign(campaign, args.out, scheduler=args.scheduler, workers=args.workers,
                           resume=args.resume, progress=not args.quiet,
                           flush_seconds=args.flush_seconds, report=not args.no_report,
                           reuse=not args.no_reuse)
    except KeyboardInterrupt:
        print(f"interrupted: the finished runs are saved in {args.out}; run the same command "
              f"with --resume to run the rest", file=sys.stderr)
        return 130
    return 0 if not res.interrupted else 1


def _checked_samples(campaign: Any) -> str:
    """What ``Campaign.check`` checked: every sample, or its first ones (a large campaign)."""
    from mobman_pin.campaigns.spec import CHECK_SAMPLES

    if campaign.n_samples <= CHECK_SAMPLES:
        return "every sample's scenario is valid"
    return f"the first {CHECK_SAMPLES} samples' scenarios are valid (of {campaign.n_samples})"


def _add_campaign(sub: Subparsers) -> None:
    p = sub.add_parser("campaign", help="run a robustness campaign (Monte Carlo and sweeps) on "
                       "Dask: one row per run in DIR/results.parquet, DIR/summary.md, figures",
                       description="Run every sample of a campaign file with every controller "
                       "on a Dask cluster (a local one by default) and write DIR/results.parquet "
                       "(one row per run), DIR/summary.md and DIR/figures/. See "
                       "docs/campaigns.md.")
    p.add_argument("campaign", metavar="CAMPAIGN.toml", help="the campaign file")
    p.add_argument("--out", metavar="DIR",
                   help="the campaign folder (required to run): a new or empty folder, or this "
                        "campaign's folder with --resume (any other folder is refused)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="a running Dask scheduler, e.g. tcp://10.0.0.5:8786 (default: start a "
                        "local cluster)")
    p.add_argument("--workers", type=_positive_int, metavar="N",
                   help="local worker processes, one thread each (default: one per core)")
    p.add_argument("--resume", action="store_true",
                   help="continue the campaign in DIR: run only the runs not in its results")
    p.add_argument("--flush-seconds", type=_nonnegative_float, default=5.0, metavar="S",
                   help="write finished rows to disk at least this often (default 5; 0: "
                        "after every run)")
    p.add_argument("--dry-run", action="store_true",
                   help="check every sample's scenario and print the campaign; run nothing")
    p.add_argument("--no-report", action="store_true",
                   help="skip summary.md and the figures (write them later with "
                        "mobman_pin.campaigns.write_report(DIR))")
    p.add_argument("--no-reuse", action="store_true",
                   help="build every run afresh: no worker keeps the robot, start pose, models "
                        "or gains it built for the next runs whose inputs they share (the "
                        "rows are the same; slower)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_campaign)


#: subcommand registrars, in the order of ``mobman --help``; add new subcommands here
SUBCOMMANDS: list[Callable[[Subparsers], None]] = [
    _add_describe,
    _add_robots,
    _add_compose,
    _add_scenarios,
    _add_simulate,
    _add_replay,
    _add_reproduce,
    _add_campaign,
    _add_schema,
]


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand of :data:`SUBCOMMANDS`."""
    parser = argparse.ArgumentParser(
        prog="mobman",
        description="Hybrid force/motion control of URDF mobile manipulators with DC motors. "
                    "Without a subcommand: describe the paper's robot.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for add in SUBCOMMANDS:
        add(sub)
    parser.set_defaults(commands=tuple(sub.choices))
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code.

    Args:
        argv: the arguments after ``mobman`` (default: ``sys.argv[1:]``).

    Returns:
        0 when the command succeeded, 1 for an error it explains (``error: ...``), 2 for bad
        arguments, 130 after Ctrl-C (the partial run of ``simulate`` is saved).
    """
    old_handler = signal.getsignal(signal.SIGINT)
    old_show = warnings.showwarning
    try:
        code = _main(argv)
    except KeyboardInterrupt:  # Ctrl-C before or between the steps of a command
        from mobman_pin.sim.faults import acknowledge_interrupt

        acknowledge_interrupt()
        print("interrupted (Ctrl-C)", file=sys.stderr)
        code = 130
    except BrokenPipeError:  # `mobman describe | head`: the reader closed the pipe; no traceback
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # the interpreter's final flush goes nowhere
        code = 0
    finally:
        warnings.showwarning = old_show
        from mobman_pin.sim.faults import restore_sigint

        restore_sigint(old_handler)
    if argv is None:  # the command itself (not a call from Python): exit, threads or not
        _exit_past_user_threads(code)
    return code


def _exit_past_user_threads(code: int) -> None:
    """Exits the process at once when threads a controller started are still running.

    Python would wait for them at exit (forever, for a thread blocked on a device); the run is
    saved by then, so the command says so and exits with ``code``. Returns when there are none.
    """
    from mobman_pin.sim.faults import user_threads

    left = user_threads()
    if not left:
        return
    names = ", ".join(repr(t.name) for t in left[:5]) + (" ..." if len(left) > 5 else "")
    print(f"note: {len(left)} thread(s) started by user code are still running ({names}); "
          "exiting without waiting for them", file=sys.stderr)
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    finally:
        os._exit(code)


def _print_notes(e: BaseException) -> None:
    """Prints an error's notes (``add_note``: e.g. a diverged run's joint limits), indented."""
    for note in getattr(e, "__notes__", ()):
        print(f"  {note}", file=sys.stderr)


def _show_warning(message: Any, category: type[Warning], filename: str, lineno: int,
                  file: Any = None, line: str | None = None) -> None:
    """Prints a mobman-pin warning as one line ``warning: <message>`` on stderr."""
    from mobman_pin.exceptions import MobmanWarning

    if issubclass(category, MobmanWarning):
        print(f"warning: {message}", file=sys.stderr)
    else:
        _default_showwarning(message, category, filename, lineno, file, line)


def _near_command(argv: Sequence[str], commands: Sequence[str],
                  parser: argparse.ArgumentParser) -> str | None:
    """A one-line error with near names for an unknown subcommand, or None."""
    import difflib

    first = next((a for a in argv if not a.startswith("-")), None)
    if first is None or first in commands or not commands:
        return None
    near = difflib.get_close_matches(first, commands, n=3, cutoff=0.6)
    hint = f"did you mean {', '.join(map(repr, near))}? " if near else ""
    return (f"{parser.format_usage().rstrip()}\nmobman: error: unknown command {first!r}; "
            f"{hint}the commands are {', '.join(commands)}")


def _main(argv: Sequence[str] | None) -> int:
    from mobman_pin.sim.faults import install_sigint

    install_sigint()
    warnings.showwarning = _show_warning
    args_list = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    bad = _near_command(args_list, parser.get_default("commands"), parser)
    if bad is not None:
        print(bad, file=sys.stderr)
        return 2
    try:
        args = parser.parse_args(args_list)
    except SystemExit as e:  # argparse: --help (0) or bad arguments (2)
        return int(e.code) if isinstance(e.code, int) else (0 if e.code is None else 2)
    func = getattr(args, "func", None)
    try:
        if func is None:
            print(_load(DEFAULT_ROBOT).describe())
            return 0
        return int(func(args))
    except MobmanError as e:
        print(f"error: {e}", file=sys.stderr)
        _print_notes(e)
        code = getattr(e, "exit_code", 1)  # e.g. 3: a campaign whose cluster left runs unrun
        return code if isinstance(code, int) and code > 0 else 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

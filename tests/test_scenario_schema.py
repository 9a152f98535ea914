"""docs/scenarios.md is generated from mobman_pin.scenarios.schema, and the schema's keys are the
keys the parser reads: found in the parser's source (every literal key a section's table is
asked for), not copied by hand."""

from __future__ import annotations

import ast
import inspect
from pathlib import Path

from mobman_pin.results import bounds
from mobman_pin.scenarios import parse, parse_scenario
from mobman_pin.scenarios.schema import SCHEMA, schema_markdown

ROOT = Path(__file__).resolve().parents[1]
_METHODS = {"string", "number", "optional_number", "integer", "vector", "names", "numbers",
            "number_map", "raw", "has", "table"}

#: (function, the name of its Table variable) -> the schema section it reads
_SECTIONS = {
    ("parse_scenario", "top"): "",
    ("_robot", "t"): "robot",
    ("_contact", "t"): "contact",
    ("_friction", "t"): "contact.friction",
    ("_coordinates", "t"): "coordinates",
    ("_trajectory", "s"): "trajectory.<coordinate>",
    ("_force", "t"): "force",
    ("_initial", "t"): "initial",
    ("_controller", "t"): "controller",
    ("_controller", "a"): "controller.auto",
    ("_plant", "t"): "plant.<plant>",
    ("_plant", "m"): "plant.<plant>.motors",
    ("_plant", "s"): "plant.<plant>.motors.scale",
    ("_disturbance", "t"): "disturbance",
    ("_disturbance", "d"): "disturbance.forces[]",
    ("_simulation", "t"): "simulation",
    ("parse_bounds", "t"): "targets",
    ("parse_bounds", "b"): "targets.<bound>",
}


def _module_tuples(mod) -> dict[str, tuple[str, ...]]:
    """The module's constant tuples (and dict keys) of strings, by name."""
    out = {}
    for k, v in vars(mod).items():
        if isinstance(v, tuple) and v and all(isinstance(x, str) for x in v):
            out[k] = v
        elif isinstance(v, dict) and v and all(isinstance(x, str) for x in v) and k.startswith("_"):
            out[k] = tuple(v)
    return out


def _keys_read(mod) -> dict[tuple[str, str], set[str]]:
    """(function, table variable) -> the literal keys it reads, from the module's source.

    A key is the literal first argument of a Table method call (``t.number("offset")``), the
    second of ``_flag(t, "unilateral")``, or each string of a tuple a loop over it names
    (``for k in _MOTOR_FIELDS: m.numbers(k, ...)``, ``for key in ("a", "b"): t.table(key)``).
    """
    tree = ast.parse(inspect.getsource(mod))
    consts = _module_tuples(mod)
    out: dict[tuple[str, str], set[str]] = {}
    for fn in [n for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)]:
        loops: dict[str, set[str]] = {}  # a loop variable -> every string it runs over
        for node in ast.walk(fn):
            if isinstance(node, (ast.For, ast.comprehension)) and isinstance(node.target, ast.Name):
                it = node.iter
                got = loops.setdefault(node.target.id, set())
                if isinstance(it, ast.Name) and it.id in consts:
                    got.update(consts[it.id])
                elif isinstance(it, ast.Tuple) and all(isinstance(e, ast.Constant)
                                                       for e in it.elts):
                    got.update(e.value for e in it.elts)
                elif (isinstance(it, ast.Call) and isinstance(it.func, ast.Attribute)
                      and it.func.attr == "items" and isinstance(it.func.value, ast.Name)
                      and it.func.value.id in consts):
                    got.update(consts[it.func.value.id])
        for node in ast.walk(fn):
            if not isinstance(node, ast.Call):
                continue
            f = node.func
            var = arg = None
            if isinstance(f, ast.Attribute) and f.attr in _METHODS and isinstance(f.value, ast.Name):
                var, arg = f.value.id, node.args[0] if node.args else None
            elif isinstance(f, ast.Name) and f.id == "_flag" and len(node.args) == 2:
                var, arg = getattr(node.args[0], "id", None), node.args[1]
            if var is None or arg is None:
                continue
            keys = out.setdefault((fn.name, var), set())
            if isinstance(arg, ast.Constant) and isinstance(arg.value, str):
                keys.add(arg.value)
            elif isinstance(arg, ast.Name) and arg.id in loops:
                keys.update(loops[arg.id])
    return out


def test_the_schema_has_exactly_the_keys_the_parser_reads():
    read = _keys_read(parse)
    read.update({k: v for k, v in _keys_read(bounds).items() if k[0] == "parse_bounds"})
    # the removed keys are read to refuse them
    read[("_simulation", "t")] |= set(parse._REMOVED_KEYS)
    seen = set()
    for where, section in _SECTIONS.items():
        keys = read.get(where, set())
        doc = {k for k in SCHEMA[section] if not k.startswith("<")}
        if section == "":  # the top level: its tables are sections of their own
            tables = {s.split(".")[0] for s in SCHEMA if s} | {"plant"}
            assert keys - doc <= tables, sorted(keys - doc - tables)
            keys = keys & doc | (keys - tables)
        assert keys == doc, (section, sorted(keys - doc), sorted(doc - keys))
        seen.add(section)
    free = {"trajectory", "sensors"}  # sections keyed by names (coordinates, channels)
    assert set(SCHEMA) - seen <= free, sorted(set(SCHEMA) - seen - free)


def test_docs_scenarios_md_is_the_generated_text():
    text = (ROOT / "docs" / "scenarios.md").read_text(encoding="utf-8")
    assert text == schema_markdown() + "\n", (
        "docs/scenarios.md is out of date: regenerate it with python -c 'from "
        "mobman_pin.scenarios.schema import schema_markdown; print(schema_markdown())' > "
        "docs/scenarios.md")


def test_every_documented_default_key_parses():
    """A scenario with one key of each of a few sections written out parses (the schema's
    names are the parser's, spelled the same)."""
    sc = parse_scenario(
        '[robot]\nspec = "paper"\nlocked_prefixes = []\n'
        '[contact]\nframe = "tip"\nnormal = [0.0, 0.0, 1.0]\noffset = 0.7\n'
        '[force]\nsetpoint = 1.0\n'
        '[trajectory]\nbase_x = { kind = "move", by = 0.1, duration = 1.0, start = 0.5 }\n'
        'arm_joint1 = { kind = "sine", amplitude = 0.1, omega = 1.0, ramp = 1.0 }\n'
        '[initial]\nallow_collisions = [["a", "b"]]\n'
        '[plant.true.motors]\nsizing = "urdf"\nsupply = 24.0\n')
    assert sc.plant_true.motors.sizing == "urdf" and sc.plant_true.motors.supply == 24.0
    assert sc.initial.allow_collisions == (("a", "b"),)
    assert sc.trajectory.coordinates == ("base_x", "arm_joint1")

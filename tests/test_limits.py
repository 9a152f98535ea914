"""Limits checked before work (issue 25, points 4 and 5).

TOML files (size, nesting, key length, integers) are refused before tomllib parses them; sensor
parameters, contact normals, automatic gains and force set-points are checked before a run;
run folders are read defensively (shapes, dtypes, lengths, the writer's version, the summary's
type), each error naming the file. The command-line cases are in tests/bad_inputs/limits_*.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
import tomllib
import zipfile
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from mobman_pin.exceptions import (
    CampaignError,
    GainError,
    MobmanWarning,
    ReplayError,
    ResultsError,
    ScenarioError,
    URDFError,
)
from mobman_pin.results.rundir import (
    FORMAT_VERSION,
    MANIFEST_KEY,
    load,
    read_summary,
    read_trajectory,
    write_run,
)
from mobman_pin.scenarios import load_scenario, parse_scenario
from mobman_pin.toml_io import (
    MAX_KEY_LENGTH,
    MAX_TOML_BYTES,
    MAX_TOML_BYTES_ENV,
    MAX_TOML_DEPTH,
    loads_toml,
    max_toml_bytes,
    read_toml_file,
)

CORPUS = Path(__file__).parent / "bad_inputs"
_SCRIPT = Path(sys.executable).with_name("mobman")
MOBMAN = [str(_SCRIPT)] if _SCRIPT.exists() else [sys.executable, "-m", "mobman_pin.cli"]


@pytest.fixture(scope="module")
def base() -> str:
    """The valid scenario the bad-input cases derive from (the paper robot, 0.2 s)."""
    text = (CORPUS / "sc_required_key_typo.toml").read_text(encoding="utf-8")
    return text.replace("duraton = ", "duration = ")


def _parse(text: str, tmp_path: Path):
    return parse_scenario(text, path=tmp_path / "s.toml")


# -- TOML: size, depth, keys, integers --------------------------------------------------------


@pytest.mark.parametrize("nest", ["[" * 100_000 + "]" * 100_000,
                                  "{a = " * 20_000 + "1" + "}" * 20_000])
def test_deep_nesting_is_refused_before_tomllib(base, tmp_path, nest, monkeypatch):
    """Arrays or inline tables nested 10^5 deep: a ScenarioError with the line and the limit,
    and tomllib is never called (it would raise RecursionError)."""
    monkeypatch.setattr(tomllib, "loads", lambda *a, **k: pytest.fail("tomllib ran"))
    with pytest.raises(ScenarioError, match=rf"line \d+: .*nested more than {MAX_TOML_DEPTH}"):
        _parse(base + f"\nx = {nest}\n", tmp_path)


def test_nesting_by_dotted_keys_is_refused(base, tmp_path):
    """Depth made of dotted keys and table headers is counted on the parsed document."""
    with pytest.raises(ScenarioError, match=rf"a\.a\.a.*nested 33 levels.*{MAX_TOML_DEPTH}"):
        _parse(base.replace('name = "bad"', 'name = "bad"\n' + ".".join(["a"] * 33) + " = 1"),
               tmp_path)
    with pytest.raises(ScenarioError, match="nested"):
        _parse(base + "\n[" + ".".join(["b"] * 40) + "]\n", tmp_path)
    # the deepest a scenario needs passes
    _parse(base + "\n[sensors.encoders]\ndelay = 1\n", tmp_path)


def test_long_dotted_key_is_refused_at_once(base, tmp_path):
    """A 200 kB dotted key (MemoryError after 34 s in tomllib) is refused in well under 1 s."""
    key = ".".join(["a"] * 100_000)
    t0 = time.perf_counter()
    with pytest.raises(ScenarioError, match=rf"a key of 199,999 characters.*{MAX_KEY_LENGTH}"):
        _parse(key + " = 1\n" + base, tmp_path)
    assert time.perf_counter() - t0 < 1.0
    for text in ('"' + "q" * 2000 + '" = 1\n', "[" + "t" * 2000 + "]\n",
                 "x = {" + "k" * 2000 + " = 1}\n", "[[" + "u" * 2000 + "]]\n"):
        with pytest.raises(ScenarioError, match="a key of"):
            _parse(base + "\n" + text, tmp_path)


@pytest.mark.parametrize(("old", "new", "key"), [
    ("seed = 0", "seed = " + "9" * 400, "simulation.seed"),
    ("K_p = [1.0, 1.0, 1.0]", "K_p = [1.0, -1" + "0" * 19 + ", 1.0]", r"controller.gains.K_p\[1\]"),
    ("log_every = 10", f"log_every = {2**63}", "simulation.log_every"),
])
def test_integers_beyond_64_bits_name_the_key(base, tmp_path, old, new, key):
    """A 400-digit integer (OverflowError today) and anything past +-2^63: the key is named."""
    with pytest.raises(ScenarioError, match=rf"^{key}: an integer of \d+ digits.*64-bit"):
        _parse(base.replace(old, new), tmp_path)
    _parse(base.replace(old, old.replace("0", str(2**62)) if "seed" in old else old), tmp_path)


def test_integer_past_the_conversion_limit(base, tmp_path):
    """5000 digits: tomllib's own ValueError (Python's 4300-digit limit) becomes a message."""
    with pytest.raises(ScenarioError, match=r"line \d+: an integer of more than 4300 digits"):
        _parse(base.replace("seed = 0", "seed = " + "7" * 5000), tmp_path)


def test_file_size_limit_and_its_variable(base, tmp_path, monkeypatch):
    """A scenario above 1 MB is refused before it is read, with the variable that raises the
    limit; with the variable raised it loads."""
    big = tmp_path / "big.toml"
    big.write_text(base + ("# padding\n" * 150_000), encoding="utf-8")
    assert big.stat().st_size > MAX_TOML_BYTES
    with pytest.raises(ScenarioError, match=rf"1,000,000 bytes.*{MAX_TOML_BYTES_ENV}"):
        load_scenario(big)
    with pytest.raises(ScenarioError, match="above the limit"):
        parse_scenario(big.read_text(encoding="utf-8"))
    monkeypatch.setenv(MAX_TOML_BYTES_ENV, "2e6")
    assert max_toml_bytes() == 2_000_000
    assert load_scenario(big).simulation.duration == pytest.approx(0.2)
    monkeypatch.setenv(MAX_TOML_BYTES_ENV, "lots")
    with pytest.raises(ScenarioError, match=f"<environment>: {MAX_TOML_BYTES_ENV}"):
        load_scenario(big)


@pytest.mark.skipif(not Path("/dev/zero").exists(), reason="no /dev/zero")
def test_endless_file_is_read_only_up_to_the_limit():
    """A device without end (its size is 0 for stat) is read up to the limit, then refused."""
    with pytest.raises(ScenarioError, match="above the limit"):
        load_scenario("/dev/zero")


def test_a_campaign_reader_gets_its_own_error(tmp_path):
    """The limits serve campaign files too: the error class is the caller's."""
    with pytest.raises(CampaignError, match="nested more than"):
        loads_toml("x = " + "[" * 50 + "]" * 50, "c.toml", "campaign", CampaignError)
    f = tmp_path / "c.toml"
    f.write_bytes(b"name = '\xff'\n")
    with pytest.raises(CampaignError, match="not UTF-8"):
        read_toml_file(f, "campaign", CampaignError)


TRICKY = "\n".join([
    '# a comment with [[[[ {{{{ and = and "quotes" and \'single\' and """ and \'\'\'',
    'title = "brackets [[[[ {{{{ in a string, an escaped quote \\" and a # hash"',
    "lit = 'C:\\path\\[not an array'",
    'ml = """',
    'multi-line [[[[ {{{{ with "quotes" and \\""" inside',
    'and a last "" """"',
    "ml_lit = '''",
    "literal [[[[ '' inside",
    "'''''",
    '[[arr.of.tables]]',
    'name = "one"',
    '[[arr.of.tables]]',
    'name = "two"',
    '[table."quoted.key [x]"]',
    'inline = { a = [1, [2, [3]]], "b c" = { d = "}" } }',
    'nums = [',
    '  1, 2,  # a comment [[',
    '  3,',
    ']',
    'when = 1979-05-27T07:32:00.999Z',
    'floats = [1.5e3, -0.0, inf, nan]',
    'big = 9223372036854775807',
    'small = -9223372036854775808',
]) + "\n"


def test_the_scan_accepts_what_tomllib_accepts():
    """Strings, comments, arrays of tables, quoted keys, multi-line values: no false alarm."""
    got = loads_toml(TRICKY)
    want = tomllib.loads(TRICKY)
    assert json.dumps(got, default=str, sort_keys=True) == \
        json.dumps(want, default=str, sort_keys=True)


def test_shipped_scenarios_pass_the_limits():
    """Every shipped scenario parses under the limits."""
    from mobman_pin.resources import scenario_path

    files = sorted(scenario_path("paper").parent.glob("*.toml"))
    assert len(files) >= 4
    for f in files:
        load_scenario(f)


def test_a_large_valid_file_scans_in_linear_time(tmp_path):
    """Close to the size limit, a file of numbers is read, and the check scales linearly: ten
    times the numbers take well under 40 times as long (a quadratic scan would take 100 times;
    a ratio of best-of-3 times, so a busy machine slows both alike)."""
    def best(count: int) -> float:
        text = "x = [" + ", ".join(["1.25"] * count) + "]\n"
        assert len(text) < MAX_TOML_BYTES
        out = []
        for _ in range(3):
            t0 = time.perf_counter()
            assert len(loads_toml(text)["x"]) == count
            out.append(time.perf_counter() - t0)
        return min(out)

    assert best(160_000) < 40 * best(16_000)


# -- sensors ----------------------------------------------------------------------------------


@pytest.mark.parametrize(("table", "match"), [
    ("[sensors.encoders]\ndelay = 1000000000000\n",
     r"sensors\.encoders\.delay: a delay of 1e\+12 control periods is above the limit of 100000"),
    ("[sensors.force]\ndelay = 400\n",
     r"sensors\.force\.delay: .*as long as the run or longer.*the limit is 399 periods"),
    ("[sensors.velocity]\ndelay = 2.5\n", r"sensors\.velocity\.delay: expected an integer"),
    ("[sensors.encoders]\ncounts_per_rev = 4096.5\n",
     r"sensors\.encoders\.counts_per_rev: .*whole number, got 4096\.5"),
    ("[sensors.encoders]\ncounts_per_rev = 1e15\n", r"counts_per_rev: .*2\^40"),
    ("[sensors.current]\nresolution = 1e-310\n", r"sensors\.current\.resolution: .*subnormal"),
    ("[sensors.encoders]\nlinear_resolution = 5e-324\n", r"linear_resolution: .*subnormal"),
])
def test_sensor_parameters_are_refused_with_the_key(base, tmp_path, table, match):
    """Delays beyond the limit or the run, fractional counts, subnormal resolutions."""
    with pytest.raises(ScenarioError, match=match):
        _parse(base + "\n" + table, tmp_path)


def test_sensor_parameters_at_their_limits_pass(base, tmp_path):
    """A delay one period short of the run, counts written as 4096.0, the smallest normal
    resolution."""
    sc = _parse(base + f"\n[sensors.force]\ndelay = 399\n[sensors.encoders]\n"
                       f"counts_per_rev = 4096.0\nlinear_resolution = {sys.float_info.min!r}\n",
                tmp_path)
    assert sc.sensors.force.delay == 399
    assert sc.sensors.encoders.counts_per_rev == 4096
    assert isinstance(sc.sensors.encoders.counts_per_rev, int)


def test_delay_line_allocates_nothing_up_front():
    """A delay line of 10^12 periods (a MemoryError before) costs only what it has seen."""
    from mobman_pin.plant.sensors import _Delay

    d = _Delay(10**12)
    x = np.arange(3.0)
    assert d(x) is x and d(x + 1) is x and len(d.buf) == 2
    d3 = _Delay(3)
    assert [int(d3(np.array([k]))[0]) for k in range(7)] == [0, 0, 0, 0, 1, 2, 3]


def test_quantize_by_a_tiny_step_is_finite():
    """A step below the spacing of the values quantizes nothing (no inf, no NaN)."""
    from mobman_pin.plant.sensors import quantize

    x = np.array([1.0, -2.0, 0.0, 3e-310])
    out = quantize(x, 1e-310)
    assert np.all(np.isfinite(out))
    np.testing.assert_array_equal(out[:3], x[:3])


# -- contact normals, gains, force set-points --------------------------------------------------


def test_huge_and_tiny_normals(base, tmp_path):
    """A normal of 1e200 normalizes (it gave (0, 0, 0) and a RuntimeWarning); one of 1e-300 is
    zero; the offset is divided by the true length."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        c = _parse(base.replace("normal = [0.0, 0.0, 1.0]", "normal = [0.0, 0.0, 1e200]")
                   .replace("offset = 0.7", "offset = 7e199"), tmp_path).contact
    assert c.normal == (0.0, 0.0, 1.0) and c.offset == pytest.approx(0.7)
    c = _parse(base.replace("normal = [0.0, 0.0, 1.0]", "normal = [3e200, 0.0, 4e200]"),
               tmp_path).contact
    np.testing.assert_allclose(c.normal, [0.6, 0.0, 0.8])
    with pytest.raises(ScenarioError, match=r"contact\.normal: .*zero"):
        _parse(base.replace("normal = [0.0, 0.0, 1.0]", "normal = [1e-300, 0.0, 1e-300]"),
               tmp_path)
    with pytest.raises(ScenarioError, match=r"contact\.offset: .*not a finite"):
        _parse(base.replace("normal = [0.0, 0.0, 1.0]", "normal = [0.0, 0.0, 1e-11]")
               .replace("offset = 0.7", "offset = 1e300"), tmp_path)


def test_plane_contact_normalizes_a_huge_normal():
    """The constraint's own normalization scales first too."""
    from mobman_pin.exceptions import ConstraintError
    from mobman_pin.model.constraints import PlaneContact
    from mobman_pin.robot import load_robot

    robot = load_robot("paper")
    pc = PlaneContact(robot, "tip", (0.0, 1e200, 1e200), 0.0)
    np.testing.assert_allclose(pc.normal, [0.0, math.sqrt(0.5), math.sqrt(0.5)])
    for bad in ((0.0, 0.0, 0.0), (0.0, 0.0, float("inf")), (1e-300, 0.0, 0.0)):
        with pytest.raises(ConstraintError, match="non-zero"):
            PlaneContact(robot, "tip", bad, 0.0)


def test_automatic_gains_without_a_motion_coordinate():
    """Every arm joint locked or fixed leaves no motion coordinate: a GainError, not a
    zero-size array."""
    from mobman_pin.controllers.autogains import size_gains

    nominal = SimpleNamespace(model=SimpleNamespace(p=1, k=1, n=3, motion=[]),
                              motors=SimpleNamespace())
    with pytest.raises(GainError, match="no motion coordinate.*locked.*fixed"):
        size_gains(nominal, [np.zeros(3)], lambda t: None, controller="robust",
                   dt_control=1e-3, duration=1.0)


def test_automatic_start_pose_on_an_arm_all_locked(tmp_path):
    """The default start pose ("auto") on an arm whose joints are all locked: a MobmanError
    saying so (it was a zero-size-array ValueError, before the gains are sized)."""
    from mobman_pin.exceptions import MobmanError
    from mobman_pin.scenarios.runner import build

    text = (CORPUS / "limits_arm_all_locked.toml").read_text(encoding="utf-8")
    text = text.replace('[initial]\npose = "joints"\nposition = { base_y = 0.0 }\n', "")
    assert "[initial]" not in text
    with pytest.raises(MobmanError, match="arm"):
        build(_parse(text, tmp_path))


def test_a_force_beyond_the_effort_limits_is_refused(base, tmp_path):
    """1e9 N without a voltage limit (exit 0 before): beyond the URDF's effort limits."""
    from mobman_pin.scenarios.runner import build

    with pytest.raises(ScenarioError, match=r"force\.setpoint: .*1e\+09 N is beyond the joints"
                                            r".*effort limit 1000.*at most about"):
        build(_parse(base.replace("setpoint = 10.0", "setpoint = 1e9"), tmp_path))
    build(_parse(base.replace("setpoint = 10.0", "setpoint = 100.0"), tmp_path))


# -- run folders ------------------------------------------------------------------------------


@pytest.fixture
def run(tmp_path) -> Path:
    n = 20
    return write_run(tmp_path / "run", {"t": (np.linspace(0, 1, n), "s"),
                                        "q": (np.zeros((n, 7)), "m|rad"),
                                        "zeta_d": (np.zeros((n, 3)), "m|rad"),
                                        "flag": (np.zeros(n, bool), "-")},
                     {"robot": "paper"}, scenario_text="name = 'x'\n")


def _rewrite(run: Path, change) -> None:
    """Rewrites trajectory.npz with ``change(arrays, manifest)`` applied."""
    with np.load(run / "trajectory.npz", allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    manifest = json.loads(str(arrays.pop(MANIFEST_KEY)))
    change(arrays, manifest)
    np.savez(run / "trajectory.npz", **arrays, **{MANIFEST_KEY: np.array(json.dumps(manifest))})


def _lengths(a, m):
    a["q"] = a["q"][:15]
    m["signals"]["q"]["shape"] = [15, 7]


def _future(a, m):
    m["version"] = FORMAT_VERSION + 1


def _dtype(a, m):
    a["q"] = a["q"].astype(np.float32)


def _shape(a, m):
    m["signals"]["zeta_d"]["shape"] = [20, 4]


def _entry(a, m):
    m["signals"]["q"] = {"shape": "20x7", "dtype": "<f8", "unit": "rad"}


def _not_dict(a, m):
    m.clear()
    m["format"] = "mobman-pin-run"
    m["version"] = 1
    m["signals"] = ["t", "q"]


def _strings(a, m):
    a["flag"] = np.array(["a"] * 20)
    m["signals"]["flag"]["dtype"] = a["flag"].dtype.str


def _bool_version(a, m):
    m["version"] = True


RUN_FAULTS = [
    (_lengths, r"signal 'q' has 15 rows but 't' has 20"),
    (_future, rf"newer mobman-pin \(run format version {FORMAT_VERSION + 1}; .*upgrade"),
    (_dtype, r"signal 'q' has dtype <f4, manifest <f8"),
    (_shape, r"signal 'zeta_d' has shape \(20, 3\), manifest \[20, 4\]"),
    (_entry, r"the manifest's entry for 'q' must be"),
    (_not_dict, r"the manifest's signals must be an object"),
    (_strings, r"signal 'flag' has dtype <U1: not numbers"),
    (_bool_version, r"version must be an integer"),
]


@pytest.mark.parametrize(("change", "match"), RUN_FAULTS, ids=[f.__name__ for f, _ in RUN_FAULTS])
def test_load_names_the_file_and_the_fault(run, change, match):
    """Each fault of trajectory.npz is a ResultsError naming the file."""
    load(run)
    _rewrite(run, change)
    with pytest.raises(ResultsError, match=match) as e:
        load(run)
    assert str(e.value).startswith(str(run / "trajectory.npz"))


@pytest.mark.parametrize(("change", "match"), RUN_FAULTS[:1] + RUN_FAULTS[6:7],
                         ids=["lengths", "strings"])
def test_replay_reads_defensively(run, change, match):
    """replay_run refuses the same faults (a ReplayError naming the file) before drawing."""
    from mobman_pin.replay import replay_run

    _rewrite(run, change)
    with pytest.raises(ReplayError, match=rf"trajectory\.npz: {match}"):
        replay_run(run, None, robot=None)


def test_replay_of_a_future_run(run):
    from mobman_pin.replay import replay_run

    _rewrite(run, _future)
    with pytest.raises(ReplayError, match="newer mobman-pin"):
        replay_run(run, None, robot=None)


@pytest.mark.parametrize(("text", "match"), [
    ("[1, 2, 3]", "must be a JSON object .*got a list"),
    ('"paper"', "got a string"),
    ("null", "got null"),
    ("[" * 100_000 + "]" * 100_000, "nested too deeply|not JSON"),
    ('{"robot": "pap', "not JSON"),
])
def test_summary_must_be_an_object(run, text, match):
    """A summary.json that is not a JSON object: load, read_summary and replay_run say so."""
    from mobman_pin.replay import replay_run

    (run / "summary.json").write_text(text)
    for read in (load, read_summary):
        with pytest.raises(ResultsError, match=match) as e:
            read(run)
        assert str(e.value).startswith(str(run / "summary.json"))
    with pytest.raises(ReplayError, match="summary.json"):
        replay_run(run, None, robot=None)


@pytest.mark.parametrize("plane", [{"normal": [0, 0]}, {"normal": [0, 0, 1], "offset": "x"},
                                   "up", {"normal": [0, 0, None], "offset": 0}])
def test_replay_refuses_a_malformed_plane(run, plane):
    from mobman_pin.replay import replay_run

    (run / "summary.json").write_text(json.dumps({"robot": "paper", "plane": plane}))
    with pytest.raises(ReplayError, match=r"summary\.json: plane must be"):
        replay_run(run, None, robot=None)


def test_huge_header_is_refused_before_allocation(run):
    """An array whose .npy header claims 8 TB (manifest agreeing) is refused from the headers:
    nothing is allocated."""
    npz = run / "trajectory.npz"
    with np.load(npz, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    manifest = json.loads(str(arrays.pop(MANIFEST_KEY)))
    manifest["signals"] = {"t": {"shape": [10**6], "dtype": "<f8", "unit": "s"},
                           "q": {"shape": [10**6, 10**6], "dtype": "<f8", "unit": "m"}}
    with zipfile.ZipFile(npz, "w") as zf:
        for name, shape in (("t", (10**6,)), ("q", (10**6, 10**6))):
            with zf.open(name + ".npy", "w") as f:
                np.lib.format.write_array_header_1_0(
                    f, {"descr": "<f8", "fortran_order": False, "shape": shape})
        with zf.open(MANIFEST_KEY + ".npy", "w") as f:
            np.lib.format.write_array(f, np.array(json.dumps(manifest)))
    with pytest.raises(ResultsError, match="above the limit"):
        load(run)
    with pytest.raises(ResultsError, match="above the limit"):
        read_trajectory(run, require_manifest=False)


def test_foreign_members_and_bad_manifests(run):
    npz = run / "trajectory.npz"
    with zipfile.ZipFile(npz, "a") as zf:
        zf.writestr("notes.txt", "hello")
    with pytest.raises(ResultsError, match="holds 'notes.txt', not an array"):
        load(run)
    np.savez(npz, t=np.zeros(3), **{MANIFEST_KEY: np.array("{not json")})
    with pytest.raises(ResultsError, match="entry is not JSON"):
        load(run)
    np.savez(npz, t=np.zeros(3), **{MANIFEST_KEY: np.zeros(3)})
    with pytest.raises(ResultsError, match="is not a JSON text"):
        load(run)
    np.savez(npz, t=np.zeros(3))
    with pytest.raises(ResultsError, match="no '__manifest__' entry"):
        load(run)
    arrays, manifest = read_trajectory(run, require_manifest=False)  # replay's hand-made folder
    assert manifest is None and list(arrays) == ["t"]


def test_scenario_copy_is_bounded(tmp_path, monkeypatch):
    """A scenario text above the TOML limit is not copied into the run folder: the manifest
    records its size and hash, a warning says so; a large scenario.toml is not read back."""
    monkeypatch.setenv(MAX_TOML_BYTES_ENV, "1000")
    text = "# x\n" * 500
    with pytest.warns(MobmanWarning, match="not copied"):
        out = write_run(tmp_path / "r", {"t": (np.zeros(2), "s")}, {}, scenario_text=text)
    assert not (out / "scenario.toml").exists()
    omitted = json.loads((out / "manifest.json").read_text())["scenario_omitted"]
    assert omitted["bytes"] == 2000 and len(omitted["sha256"]) == 64
    assert load(out).scenario_text is None
    (out / "scenario.toml").write_text(text)
    with pytest.raises(ResultsError, match=rf"scenario\.toml: .*above the limit.*"
                                           rf"{MAX_TOML_BYTES_ENV}"):
        load(out)
    monkeypatch.delenv(MAX_TOML_BYTES_ENV)
    assert load(out).scenario_text == text


# -- the command line -------------------------------------------------------------------------


def _cli(argv: list[str], capsys) -> tuple[int, str]:
    from mobman_pin.cli.main import main

    rc = main(argv)
    return rc, capsys.readouterr().err


@pytest.mark.parametrize(("change", "words"), [
    (_lengths, ["trajectory.npz", "rows"]),
    (_future, ["trajectory.npz", "newer", "upgrade"]),
    (_dtype, ["trajectory.npz", "dtype"]),
], ids=["lengths", "future", "dtype"])
def test_cli_replay_faults(run, change, words, capsys, tmp_path):
    """``mobman replay`` on a damaged run folder: exit 1, one paragraph, no traceback."""
    (run / "scenario.toml").unlink()  # the robot comes from summary.json: "paper"
    _rewrite(run, change)
    rc, err = _cli(["replay", str(run), "--out", str(tmp_path / "r.html")], capsys)
    assert rc == 1 and "Traceback" not in err and "\n\n" not in err.strip()
    assert all(w in err for w in words), err
    assert not (tmp_path / "r.html").exists()


def test_cli_replay_summary_not_an_object(run, capsys, tmp_path):
    """A summary.json that is a list: one error line naming the file (it was an AttributeError
    traceback, from the command line's own reading of the summary)."""
    (run / "scenario.toml").unlink()
    (run / "summary.json").write_text("[1, 2]")
    rc, err = _cli(["replay", str(run), "--out", str(tmp_path / "r.html")], capsys)
    assert rc == 1 and "summary.json" in err and "JSON object" in err


# -- robot sizes (mobman_pin/robot/checks.py) ------------------------------------------------------


def _chain_urdf(n: int, kind: str = "revolute") -> str:
    """A chain of ``n`` joints of one type between n + 1 unit-mass links."""
    links = "".join(f'<link name="l{i}"><inertial><mass value="1"/><inertia ixx="0.01" ixy="0" '
                    f'ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>'
                    for i in range(n + 1))
    lim = '<limit lower="-1" upper="1" effort="10" velocity="1"/>' if kind != "fixed" else ""
    joints = "".join(f'<joint name="j{i}" type="{kind}"><parent link="l{i}"/>'
                     f'<child link="l{i + 1}"/><origin xyz="0 0 0.01"/><axis xyz="0 0 1"/>{lim}'
                     f'</joint>' for i in range(n))
    return f'<robot name="chain">{links}{joints}</robot>'


def test_a_10000_link_urdf_is_refused_before_pinocchio(tmp_path):
    """A 10,000-link chain (a segmentation fault inside Pinocchio's reader before): one error
    line with the count, the limit and the variable that raises it; a limit raised by the
    variable lets a 1,200-link file past this check."""
    path = tmp_path / "deep.urdf"
    path.write_text(_chain_urdf(10_000, "fixed"))
    p = subprocess.run([*MOBMAN, "describe", str(path)], capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 1 and "Traceback" not in p.stderr, p.stderr
    assert "10001 links" in p.stderr and "limit of 1000" in p.stderr
    assert "MOBMAN_MAX_LINKS" in p.stderr
    from mobman_pin.robot.checks import check_robot_size
    from mobman_pin.robot.urdf import parse_urdf

    with pytest.raises(URDFError, match="limit of 1000"):
        parse_urdf(_chain_urdf(1200, "fixed"), "x")
    os.environ["MOBMAN_MAX_LINKS"] = "2000"
    try:
        check_robot_size(parse_urdf_unchecked(_chain_urdf(1200, "fixed")), "x")
    finally:
        del os.environ["MOBMAN_MAX_LINKS"]


def parse_urdf_unchecked(text: str):
    """The <robot> element of a URDF text, parsed without the package's checks."""
    from lxml import etree

    return etree.fromstring(text.encode())


def test_too_many_moving_joints_are_refused():
    """250 moving joints (Pinocchio's data alone would take gigabytes): refused with the count
    and the limit; 150 pass the check."""
    from mobman_pin.robot.checks import check_robot_size

    with pytest.raises(URDFError, match="250 moving joints.*limit of 200.*MOBMAN_MAX_MOVING_JOINTS"):
        check_robot_size(parse_urdf_unchecked(_chain_urdf(250)), "x")
    check_robot_size(parse_urdf_unchecked(_chain_urdf(150)), "x")


def test_a_urdf_above_the_size_limit_is_refused_unread(tmp_path, monkeypatch):
    """A URDF file above MOBMAN_MAX_URDF_BYTES is refused from its size, naming the limit."""
    from mobman_pin.robot.urdf import parse_urdf

    path = tmp_path / "big.urdf"
    path.write_text(_chain_urdf(5))
    monkeypatch.setenv("MOBMAN_MAX_URDF_BYTES", "100")
    with pytest.raises(URDFError, match="above the limit of 100 bytes.*MOBMAN_MAX_URDF_BYTES"):
        parse_urdf(path, str(path))


def test_a_mesh_symlink_loop_is_refused(tmp_path):
    """A mesh path that is a symbolic-link loop: an error naming the link and the mesh."""
    from mobman_pin.robot.checks import check_mesh_paths

    (tmp_path / "a.stl").symlink_to(tmp_path / "b.stl")
    (tmp_path / "b.stl").symlink_to(tmp_path / "a.stl")
    robot = parse_urdf_unchecked('<robot name="r"><link name="base"><visual><geometry>'
                                 '<mesh filename="a.stl"/></geometry></visual></link></robot>')
    with pytest.raises(URDFError, match="'base'.*a.stl.*cannot be resolved"):
        check_mesh_paths(robot, "r", tmp_path)

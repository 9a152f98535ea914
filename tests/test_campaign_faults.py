"""Campaigns and their cluster (issue 25, point 2): a failure of the cluster is never a row.

With real `dask scheduler` / `dask worker` processes on 127.0.0.1 (started with their working
directory away from the scenario): the scheduler killed with SIGKILL mid-campaign, a worker
killed until Dask gives up on its task (KilledWorker), a truncated part file; after --resume
the table equals an uninterrupted run's. The campaign's scenario names its own URDF and a
controller file next to it, which travel with the tasks. Plus what is checked before the first
run (the compiled engine, sample counts), kept run folders that `mobman simulate` reruns, the
report of all-pass and all-fail campaigns, counts after a resume with fewer controllers,
temporary files, and an unreachable scheduler.

The runs are 0.3 s of the paper scenario (compiled engine: a few hundredths of a second each).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import socket
import sys
import textwrap
from pathlib import Path

import pandas as pd
import pyarrow.parquet as pq
import pytest
from _spawn import Spawner

from mobman_pin import campaigns
from mobman_pin.campaigns import CampaignError, load_campaign, parse_campaign
from mobman_pin.campaigns import table as results_table
from mobman_pin.campaigns.model import max_runs, run_id
from mobman_pin.campaigns.run import _tasks, run_campaign, run_task
from mobman_pin.cli.main import main
from mobman_pin.exceptions import CampaignIncompleteError, CorruptResultsWarning, MobmanWarning
from mobman_pin.resources import scenario_path

pytestmark = pytest.mark.xdist_group("campaigns")

BIN = Path(sys.executable).parent
DASK = Path(sys.executable).with_name("dask")
PAPER = scenario_path("paper")
URDF = PAPER.parent.parent / "urdf" / "paper_robot.urdf"
#: columns that depend on the machine and the moment, not on what the run computed
MACHINE = ["wall_time_s", "loop_time_s", "host"]

#: a user's controller file: the robust law, which waits while the FIFO HOLD exists (gate >= 1:
#: its open blocks until the test opens the FIFO's other end, see release()) and kills its
#: worker process while KILL exists (gate = 2); the gate is a gain the campaign varies
GATE_PY = """\
import os

from mobman_pin.scenarios.controller_loader import make_controller

HOLD = {hold!r}
KILL = {kill!r}


def Gated(gate=0.0, **keywords):
    if gate >= 1:
        try:
            with open(HOLD, "rb") as f:  # blocks until the test releases the FIFO
                f.read()
        except FileNotFoundError:  # not held (or released already)
            pass
    if gate == 2 and os.path.exists(KILL):
        os._exit(17)  # the worker process dies, as in a crash of native code
    return make_controller("robust", keywords)  # the robust law's gains and options
"""

def hold_runs(path: Path) -> None:
    """Hold the runs with gate >= 1: a FIFO whose open blocks them (no polling)."""
    os.mkfifo(path)


def release(path: Path) -> None:
    """Release the held runs: open the FIFO's writing end (which unblocks every open), unlink
    it (later runs see no hold), close it (their read ends). Nothing to do when not held."""
    try:
        fd = os.open(path, os.O_RDWR | os.O_NONBLOCK)
    except FileNotFoundError:
        return
    try:
        os.unlink(path)
    finally:
        os.close(fd)


CAMPAIGN = """\
name = "faults"
scenario = "sc.toml"
controllers = ["gate.py:Gated", "nonrobust"]
samples = 1
seed = 5

[run]
duration = 0.3
keep_samples = [0]

[parameters.plant.true]
mass_scale = { kind = "uniform", low = 0.8, high = 1.2 }

[parameters.controller.gains]
gate = { kind = "grid", values = [0.0, 1.0, 2.0, 3.0] }

[bounds.force]
metric = "force_error"
after = 0.1
limit = 0.3
"""
N_RUNS = 8


def comparable(df: pd.DataFrame) -> pd.DataFrame:
    return df.drop(columns=MACHINE).reset_index(drop=True)


def start_cluster(spawn, cwd: Path, env: dict[str, str] | None = None, nthreads: int = 1):
    """A `dask scheduler` and one `dask worker` (with its nanny, ``nthreads`` threads) on
    127.0.0.1, started in ``cwd``; (scheduler, worker, address)."""
    assert DASK.is_file(), f"no dask command next to {sys.executable}"
    full = {**os.environ, **(env or {})}
    sched = spawn([DASK, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard"],
                  cwd=cwd, env=full)
    address = sched.wait_for(r"Scheduler at:\s+(tcp://127\.0\.0\.1:\d+)").group(1)
    worker = spawn([DASK, "worker", address, "--nthreads", str(nthreads), "--host", "127.0.0.1",
                    "--no-dashboard", "--local-directory", cwd / f"w-{sched.pid}"],
                   cwd=cwd, env=full)
    worker.wait_for(r"Registered to:\s+" + re.escape(address))
    return sched, worker, address


@pytest.fixture(scope="module")
def faults(tmp_path_factory):
    """The scenario folder (its URDF and controller file next to it), the campaign, a
    scheduler and worker started elsewhere (Dask retries a task once after its worker died),
    and the campaign's uninterrupted table run through them."""
    d = tmp_path_factory.mktemp("faults")
    scen, markers, elsewhere = d / "scenario", d / "markers", d / "elsewhere"
    for p in (scen, markers, elsewhere):
        p.mkdir()
    shutil.copy(URDF, scen / "paper_robot.urdf")
    text = PAPER.read_text().replace('spec = "paper"', 'spec = "paper_robot.urdf"')
    text = text.replace('[controller]\nname = "robust"', '[controller]\nname = "gate.py:Gated"')
    assert 'name = "gate.py:Gated"' in text and 'spec = "paper_robot.urdf"' in text
    (scen / "sc.toml").write_text(text)
    (scen / "gate.py").write_text(GATE_PY.format(hold=str(markers / "hold"),
                                                 kill=str(markers / "kill")))
    cfile = scen / "faults.toml"
    cfile.write_text(CAMPAIGN)
    spawner = Spawner()
    try:
        # 4 threads: the held runs (gate >= 1) cannot take every thread while a test holds them
        _, _, address = start_cluster(
            spawner, elsewhere, {"DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES": "1"}, nthreads=4)
        reference = run_campaign(cfile, d / "reference", scheduler=address, progress=False,
                                 log=None, report=False)
        assert reference.n_ran == N_RUNS
        yield {"dir": d, "campaign": cfile, "markers": markers, "elsewhere": elsewhere,
               "address": address, "reference": campaigns.load(d / "reference")}
    finally:
        spawner.close()


def test_the_uninterrupted_campaign(faults, monkeypatch):
    """The rows of a campaign whose scenario's URDF and controller file are next to it, run
    by a worker started elsewhere; the kept run folder holds them and reruns its row."""
    df = faults["reference"]
    c = load_campaign(faults["campaign"])
    assert list(df["run_id"]) == [r.run_id for r in c.runs()]
    assert "00000-gate.py_Gated" in set(df["run_id"])  # the file's name, as a folder name
    assert (df["status"] == "ok").all(), df[["run_id", "status", "error"]]
    assert df["passed"].any() and not df["passed"].all()  # the bound decides
    folder = faults["dir"] / "reference" / "runs" / "00000-gate.py_Gated"
    assert {p.name for p in folder.iterdir()} >= {"gate.py", "paper_robot.urdf",
                                                  "scenario.toml", "summary.json"}
    text = (folder / "scenario.toml").read_text()
    assert 'name = "gate.py:Gated"' in text and 'spec = "paper_robot.urdf"' in text
    # `mobman simulate FOLDER/scenario.toml` alone (another working directory) reruns the row
    rerun = faults["dir"] / "rerun"
    monkeypatch.chdir(faults["elsewhere"])
    assert main(["simulate", str(folder / "scenario.toml"), "--out", str(rerun), "--quiet"]) == 0
    assert_summary_is_row(rerun, df[df["run_id"] == "00000-gate.py_Gated"].iloc[0])


def assert_summary_is_row(run_folder: Path, row: pd.Series) -> None:
    summary = json.loads((run_folder / "summary.json").read_text())
    assert summary["info"]["engine"] == row["engine"]
    for col, path in results_table.SUMMARY_COLUMNS.items():
        v = summary
        for k in path:
            v = v.get(k) if isinstance(v, dict) else None
        if isinstance(v, (int, float)):
            assert float(v) == row[col], col
        else:
            assert pd.isna(row[col]), col


def test_scheduler_killed_mid_campaign(faults, spawn, tmp_path):
    """`dask scheduler` killed with SIGKILL while runs are in flight: the command exits
    non-zero naming the runs not run and the --resume command; no row is an infrastructure
    error; --resume on another scheduler completes the table as an uninterrupted run."""
    hold = faults["markers"] / "hold"
    hold_runs(hold)  # the runs with gate >= 1 wait: the kill comes mid-campaign
    out = tmp_path / "killed"
    try:
        # 4 threads: the 3 held runs (gate >= 1 of gate.py:Gated) cannot take every thread, so
        # a run that is not held always finishes (with one thread, a held run taken first by
        # the worker blocked the campaign: no part file ever came)
        sched, worker, address = start_cluster(spawn, faults["elsewhere"], nthreads=4)
        env = {**os.environ, "DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT": "3s"}
        proc = spawn([BIN / "mobman", "campaign", faults["campaign"], "--out", out,
                      "--scheduler", address, "--flush-seconds", "0", "--quiet",
                      "--no-report"], cwd=faults["elsewhere"], env=env)
        # the sign: a row written (the runs with gate >= 1 wait on the hold FIFO)
        proc.wait_until(lambda: any((out / "parts").glob("part-*.parquet")),
                        "a part file was written")
        sched.kill()
        code, _, err = proc.finish(timeout=120)
        worker.kill()  # its held task must not finish into the folder later
    finally:
        release(hold)
    done = campaigns.load(out)
    assert code != 0, err
    m = re.search(r"(\d+) of 8 runs were not run \((.*)\)", err)
    assert m, err
    assert int(m.group(1)) == N_RUNS - len(done) >= 1
    assert "connection to the Dask scheduler" in m.group(2) and "was lost" in m.group(2)
    assert f"--out {out} --resume --scheduler {address}" in err
    assert "Traceback" not in err and "distributed.client" not in err  # Dask's logs: off
    assert (done["status"] == "ok").all()  # nothing of the cluster's failure is a row
    assert not done["error"].notna().any()
    res = run_campaign(faults["campaign"], out, scheduler=faults["address"], resume=True,
                       progress=False, log=None, report=False)
    assert (res.n_done_before, res.n_ran, res.n_missing) == (len(done), N_RUNS - len(done), 0)
    pd.testing.assert_frame_equal(comparable(campaigns.load(out)),
                                  comparable(faults["reference"]), check_exact=True)


def test_worker_killed_until_dask_gives_up(faults, tmp_path):
    """A run that kills its worker process (each time: Dask's one retry too) ends in
    KilledWorker: that run is not run (no error row), the others are; --resume runs it."""
    kill = faults["markers"] / "kill"
    kill.write_text("")
    out = tmp_path / "killed_worker"
    try:
        with pytest.raises(CampaignIncompleteError) as e:
            run_campaign(faults["campaign"], out, scheduler=faults["address"],
                         progress=False, log=None, report=False)
    finally:
        kill.unlink()
    err = e.value
    assert err.exit_code == 3 and err.total == N_RUNS and err.missing >= 1
    assert any("KilledWorker" in r for r in err.reasons), err.reasons
    assert "--resume" in str(err) and f"--scheduler {faults['address']}" in str(err)
    done = campaigns.load(out)
    assert len(done) == N_RUNS - err.missing
    assert run_id(2, "gate.py:Gated") not in set(done["run_id"])  # the one that kills
    assert (done["status"] == "ok").all() and not done["error"].notna().any()
    res = run_campaign(faults["campaign"], out, scheduler=faults["address"], resume=True,
                       progress=False, log=None, report=False)
    assert res.n_ran == err.missing
    pd.testing.assert_frame_equal(comparable(campaigns.load(out)),
                                  comparable(faults["reference"]), check_exact=True)


def test_a_run_cancelled_while_the_cluster_is_there_runs_again(faults, tmp_path):
    """Tasks cancelled while the scheduler is there (from the dashboard, another client) are
    submitted again: the campaign completes, as an uninterrupted one."""
    from distributed import Future, default_client

    hold = faults["markers"] / "hold"
    hold_runs(hold)  # the runs with gate >= 1 are in flight when the first row comes
    cancelled: list[str] = []

    def cancel_the_others(row):
        if not cancelled:
            client = default_client()
            keys = [k for k in client.futures if str(k).startswith("mobman-run-")]
            client.cancel([Future(k, client) for k in keys])
            cancelled.extend(keys)
            release(hold)

    try:
        res = run_campaign(faults["campaign"], tmp_path / "cancelled",
                           scheduler=faults["address"], progress=False, log=None, report=False,
                           on_row=cancel_the_others)
    finally:
        release(hold)
    assert len(cancelled) >= 3 and (res.n_ran, res.n_missing) == (N_RUNS, 0)
    pd.testing.assert_frame_equal(comparable(campaigns.load(tmp_path / "cancelled")),
                                  comparable(faults["reference"]), check_exact=True)


def test_truncated_part_file(faults, tmp_path):
    """A part file cut short (a copy interrupted, a disk full): reading it leaves it out with
    a warning; --resume moves it to parts/corrupt/ (kept) and runs its runs again."""
    out = tmp_path / "truncated"
    shutil.copytree(faults["dir"] / "reference", out)
    c = load_campaign(faults["campaign"])
    table = pq.read_table(out / "results.parquet")
    results_table.write_table(table.slice(0, 5), out / "results.parquet")
    part = results_table.write_part(out, table.slice(5).to_pylist(), table.schema)
    data = part.read_bytes()
    part.write_bytes(data[: len(data) // 2])
    with pytest.warns(CorruptResultsWarning, match=re.escape(str(part)) + r".*left out"):
        assert len(campaigns.load(out)) == 5
    with pytest.warns(CorruptResultsWarning, match=r"moved to .*parts/corrupt/"):
        res = run_campaign(c, out, scheduler=faults["address"], resume=True, progress=False,
                           log=None, report=False)
    assert (res.n_done_before, res.n_ran) == (5, 3)
    kept = out / "parts" / "corrupt" / part.name
    assert kept.read_bytes() == data[: len(data) // 2]  # set aside, never deleted
    pd.testing.assert_frame_equal(comparable(campaigns.load(out)),
                                  comparable(faults["reference"]), check_exact=True)


def test_the_files_travel_with_the_tasks(faults, tmp_path):
    """The tasks of a campaign hold the scenario's own files: a worker started elsewhere runs
    them after the scenario's folder is gone."""
    from distributed import Client

    copy = tmp_path / "copy"
    shutil.copytree(faults["dir"] / "scenario", copy)
    c = load_campaign(copy / "faults.toml")
    specs = [r for r in c.runs() if r.sample in (1, 3)]
    tasks = _tasks(c, tmp_path / "out", specs)
    files = {name: f.read_bytes() for name, f in c.own_files().items()}
    assert sorted(files) == ["gate.py", "paper_robot.urdf"]
    shutil.rmtree(copy)
    with Client(faults["address"], timeout="30s") as client:
        results = client.gather([client.submit(run_task, t, files, pure=False) for t in tasks])
    ref = faults["reference"].set_index("run_id")
    for spec, res in zip(specs, results, strict=True):
        row = results_table.row(c, spec, c.sample_values(spec.sample), res)
        assert row["status"] == "ok", row["error"]
        for col in ["passed", "bound.force", "final.force_error_N", "rms.tracking_error"]:
            assert row[col] == ref.loc[spec.run_id, col], col


# ====================================================================== before the first run


SENSORS = """\
scenario = "paper"
samples = 2
[run]
duration = 0.05
engine = "compiled"
[parameters.sensors.force]
noise_std = { kind = "uniform", low = 0.01, high = 0.1 }
"""


def test_the_compiled_engine_is_checked_before_the_first_run(tmp_path, capsys, monkeypatch):
    """[run] engine = "compiled" runs sensor and friction parameters (one engine, issue 22);
    when the compiled engine cannot run (here: the extension made unavailable), --dry-run and
    run_campaign refuse the campaign before its first run, naming why."""
    path = tmp_path / "c.toml"
    path.write_text(SENSORS)
    assert load_campaign(path).check() == 2
    sc = tmp_path / "friction.toml"
    sc.write_text(PAPER.read_text().replace("[contact]\n", "[contact]\nfriction = { mu = 0.2 }\n"))
    c = parse_campaign('scenario = "friction.toml"\n[run]\nengine = "compiled"\n',
                       path=tmp_path / "f.toml")
    assert c.check() >= 1
    from mobman_pin.sim import _engine

    monkeypatch.setattr(_engine, "unavailable_reason",
                        lambda: "mobman_pin._core is not built (made unavailable by this test)")
    with pytest.raises(CampaignError) as e:
        load_campaign(path).check()
    assert 'engine = "compiled"' in str(e.value) and "not built" in str(e.value)
    assert main(["campaign", str(path), "--dry-run"]) == 1
    assert "not built" in capsys.readouterr().err
    with pytest.raises(CampaignError, match="not built"):
        run_campaign(path, tmp_path / "out", workers=1, progress=False, log=None)
    assert not (tmp_path / "out").exists()


def test_sample_counts_are_checked_before_drawing(tmp_path, monkeypatch):
    """10^9 samples are refused at once, naming the limit and how to raise it; above it, the
    check covers the first samples and says so before it starts."""
    big = 'scenario = "paper"\nsamples = 1000000000\n[parameters.plant.true]\n' \
          'mass_scale = { kind = "uniform", low = 0.9, high = 1.1 }\n'
    with pytest.raises(CampaignError) as e:
        parse_campaign(big)
    assert e.value.key == "samples" and "1,000,000,000 runs" in str(e.value)
    assert "MOBMAN_MAX_CAMPAIGN_RUNS" in str(e.value)
    grid = 'scenario = "paper"\n[parameters.force]\nsetpoint = { kind = "grid", start = 1.0, ' \
           'stop = 2.0, num = 2000000000 }\n'
    with pytest.raises(CampaignError, match=r"parameters\.force\.setpoint\.num: a grid of "
                                            r"2,000,000,000 points"):
        parse_campaign(grid)
    monkeypatch.setenv("MOBMAN_MAX_CAMPAIGN_RUNS", str(2 * 10**9))
    assert max_runs() == 2 * 10**9
    c = parse_campaign(big)
    with pytest.warns(MobmanWarning, match=r"checking the scenarios of samples 0-2 of "
                                           r"1,000,000,000 before the first run"):
        assert c.check(limit=3) == 3
    monkeypatch.setenv("MOBMAN_MAX_CAMPAIGN_RUNS", "many")
    with pytest.raises(CampaignError, match="MOBMAN_MAX_CAMPAIGN_RUNS: expected a positive"):
        parse_campaign(big)


def test_unreachable_scheduler_writes_nothing(tmp_path):
    import dask

    with socket.socket() as s:  # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    path = tmp_path / "c.toml"
    path.write_text('scenario = "paper"\n[run]\nduration = 0.05\n')
    with dask.config.set({"distributed.comm.timeouts.connect": "1s"}):
        with pytest.raises(CampaignError, match=r"--scheduler: cannot reach the Dask scheduler"):
            run_campaign(path, tmp_path / "out", scheduler=f"tcp://127.0.0.1:{port}",
                         progress=False, log=None)
    assert not (tmp_path / "out").exists()


# ====================================================================== run folders and reports


def test_a_kept_run_folder_reruns_its_row(tmp_path):
    """Each kept run folder's scenario.toml names its controller (with the base scenario's
    gains for its family, defaults for another) and the sampled values: `mobman simulate` on
    it alone gives the row's summary."""
    c = parse_campaign(textwrap.dedent("""\
        scenario = "paper"
        controllers = ["nonrobust", "pd"]
        samples = 1
        seed = 3
        [run]
        duration = 0.2
        keep = "all"
        [parameters.plant.true]
        mass_scale = { kind = "uniform", low = 0.8, high = 1.2 }
        """), path=tmp_path / "c.toml")
    text = c.run_text(0, "nonrobust")
    assert 'name = "nonrobust"' in text and "K_fI = 20.0" in text  # the family's gains
    pd_text = c.run_text(0, "pd")
    assert 'name = "pd"' in pd_text and "[controller.gains]" not in pd_text  # its defaults
    assert f"mass_scale = {c.sample_values(0)['plant.true.mass_scale']!r}" in text
    out = tmp_path / "camp"
    for spec, task in zip(c.runs(), _tasks(c, out, list(c.runs())), strict=True):
        row = results_table.row(c, spec, c.sample_values(0), run_task(task))
        assert row["status"] == "ok" and row["folder"] == f"runs/{spec.run_id}", row["error"]
        rerun = tmp_path / f"rerun-{spec.controller}"
        assert main(["simulate", str(out / row["folder"] / "scenario.toml"), "--out",
                     str(rerun), "--quiet"]) == 0
        assert_summary_is_row(rerun, pd.Series(row))


def _rows(c, result):
    return [results_table.row(c, spec, c.sample_values(spec.sample), result(spec))
            for spec in c.runs()]


def _folder(tmp_path: Path, c, rows, name: str) -> Path:
    out = tmp_path / name
    out.mkdir()
    (out / "campaign.json").write_text(json.dumps(c.to_dict()))
    results_table.write_part(out, rows, results_table.schema(c))
    return out


REPORT = """\
scenario = "paper"
controllers = ["robust", "nonrobust"]
samples = 4
[parameters.plant.true]
mass_scale = { kind = "uniform", low = 0.8, high = 1.2 }
[bounds]
use_defaults = false
[bounds.force]
metric = "force_error"
limit = 0.1
"""


@pytest.mark.parametrize("outcome", ["passed", "failed", "raised"])
def test_report_of_a_campaign_where_every_run_has_one_outcome(tmp_path, outcome):
    """All passed, all failed a bound, all raised: summary.md and every figure are written."""
    c = parse_campaign(REPORT)

    def result(spec):
        if outcome == "raised":
            return {"status": "error", "error": "GainError: K_p must be > 0", "engine": "auto",
                    "wall_time_s": 0.1}
        v = 0.01 if outcome == "passed" else 0.5
        return {"status": "ok", "error": None, "engine": "compiled", "wall_time_s": 0.1,
                "sim_time_s": 1.0, "bound.force": v, "pass.force": v < 0.1}

    out = _folder(tmp_path, c, _rows(c, result), outcome)
    from mobman_pin.campaigns.report import write_report

    summary = write_report(out, log=None).read_text()
    assert "runs in the table: 8 of 8" in summary
    k = 4 if outcome == "passed" else 0  # 4 of 4: the interval's round-off once broke it
    assert f"| robust | 4 | {k} |" in summary and f"| nonrobust | 4 | {k} |" in summary
    for f in ("pass_rate", "errors", "pass_rate_vs_parameters", "margin_vs_parameters"):
        assert (out / "figures" / f"{f}.png").stat().st_size > 1000


def test_counts_after_a_resume_with_fewer_controllers_and_temporary_files(faults, tmp_path):
    """A folder resumed with one of its two controllers counts that controller's runs only
    (4 of 4, not 8 of 4); what a killed campaign left half-written is removed."""
    out = tmp_path / "fewer"
    shutil.copytree(faults["dir"] / "reference", out)
    runs = out / "runs"
    for junk in (runs / ".00001-nonrobust.tmp-abc123", out / "parts" / ".part-1.parquet.x.tmp",
                 out / ".results.parquet.abc.tmp", runs / ".00000-gate.py_Gated.old-xyz"):
        junk.parent.mkdir(exist_ok=True)
        if junk.name.endswith(".tmp"):
            junk.write_text("half")
        else:
            junk.mkdir()
            (junk / "trajectory.npz").write_text("half")
    moved = runs / ".00009-nonrobust.old-qq"  # a run folder moved aside, its place empty
    moved.mkdir()
    (moved / "kept.txt").write_text("the previous run folder")
    fewer = faults["campaign"].with_name("fewer.toml")
    fewer.write_text(CAMPAIGN.replace('controllers = ["gate.py:Gated", "nonrobust"]',
                                      'controllers = ["nonrobust"]'))
    messages = []
    res = run_campaign(fewer, out, resume=True, progress=False, log=messages.append)
    assert (res.n_runs, res.n_done_before, res.n_ran) == (4, 4, 0)
    assert any("removed 5 temporary" in m for m in messages), messages
    assert "all 4 runs are done already" in " ".join(messages)
    left = sorted(p.name for p in [*out.rglob(".*")] if p.name != ".campaign.lock")
    assert left == [], left
    assert (runs / "00009-nonrobust" / "kept.txt").is_file()  # moved back, not deleted
    summary = (out / "summary.md").read_text()
    assert "runs in the table: 4 of 4; 4 more rows of runs this campaign no longer has" in summary
    assert "| nonrobust | 4 |" in summary and "| gate.py:Gated |" not in summary

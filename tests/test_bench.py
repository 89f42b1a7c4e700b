"""Batched benchmark runs (asmwarp.bench) and their tables (asmwarp.report).

Each plan a run writes is re-read and re-checked here with the independent checker, so a record
that says 'success' is tested against the plan it points to.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from asmwarp.assembly import InputError, load_assembly
from asmwarp.bench import (
    discover,
    make_tasks,
    read_result,
    read_results,
    run_bench,
    run_name,
    settings_differ,
    size_class,
)
from asmwarp.check import check_plan, clear_caches
from asmwarp.config import BenchConfig, GridPrecision
from asmwarp.fixtures import peg_in_hole
from asmwarp.plan import read_plan
from asmwarp.report import method_name, tables, write_report
from asmwarp.simulation import Scene
from asmwarp.tasks import RESULT_SCHEMA, record_plan

BUDGET_S = 60.0
"""Budget of each benchmark task here [s]: the peg comes out in well under a second."""
ORPHAN_GRACE_S = 5.0
"""How long the workers of a killed run may take to end [s]: 'within a few seconds'."""
POLL_S = 0.05
"""Period of the tests' waits on processes and files [s]."""
LINUX_ONLY = pytest.mark.skipif(not sys.platform.startswith("linux"),
                                reason=f"finds processes through /proc, which {sys.platform} has not")


def _dataset(root: Path, pegs: int, *, corrupt: bool = False) -> Path:
    """``pegs`` copies of the peg-in-hole assembly with different clearances, and optionally an
    assembly whose part file is corrupt."""
    for k in range(pegs):
        peg_in_hole(clearance=0.05 + 0.01 * k).save(root / "two" / f"peg{k}")
    if corrupt:
        bad = root / "two" / "broken"
        peg_in_hole().save(bad)
        (bad / "peg.obj").write_text("v 0 0 0\nthis is not an OBJ face line\nf 1 2 9\n")
    return root


@pytest.fixture(scope="module")
def bench_run(tmp_path_factory):
    """One local run over two pegs and a corrupt assembly (records, log folder, dataset)."""
    root = _dataset(tmp_path_factory.mktemp("dataset"), 2, corrupt=True)
    logs = tmp_path_factory.mktemp("logs")
    summary = run_bench(root, logs, seeds=[0], max_time=BUDGET_S, workers=2, progress=False)
    return summary, logs, root


def test_discover_reads_layout_and_truth(tmp_path):
    root = _dataset(tmp_path, 1)
    peg_in_hole().save(root / "rot" / "screwish")
    (root / "rot" / "screwish" / "truth.json").write_text(json.dumps({"kind": "rotational", "category": "screw"}))
    peg_in_hole().save(root / ".half-written")  # a generator's temporary folder is no assembly
    items = {i.id: i for i in discover(root)}
    assert sorted(items) == ["rot/screwish", "two/peg0"]
    assert (items["rot/screwish"].kind, items["rot/screwish"].category) == ("rotational", "screw")
    assert (items["two/peg0"].kind, items["two/peg0"].parts) == ("two-part", 2)
    with pytest.raises(InputError, match="is not a folder"):
        discover(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="no assembly"):
        discover(tmp_path / "empty")


def test_size_classes_follow_the_paper():
    assert [size_class(n) for n in (3, 9, 10, 49, 50, 120)] == ["small"] * 2 + ["medium"] * 2 + ["large"] * 2


def test_local_run_records_every_task_and_checks_plans(bench_run):
    summary, logs, _ = bench_run
    assert (summary.total, summary.ran, summary.skipped, summary.errors, summary.succeeded) == (3, 3, 0, 1, 2)
    records = {r["assembly"]: r for r in read_results(logs)}
    assert sorted(records) == ["two/broken", "two/peg0", "two/peg1"]
    broken = records["two/broken"]
    assert broken["status"] == "error" and not broken["success"]
    assert "peg.obj" in broken["error"]  # the message names the file
    run = logs / run_name("bfs", "prog-queue", False)
    assert not (run / "two" / "broken" / "seed0.plan.json").exists()  # nothing half-written
    for aid in ("two/peg0", "two/peg1"):
        rec = records[aid]
        assert rec["schema"] == RESULT_SCHEMA and rec["success"] and rec["valid"] and rec["removed"] == 1
        plan = read_plan(run / aid / rec["plan"])
        assert plan["status"] == "success" and plan["seed"] == 0
        assert check_plan(plan, load_assembly(rec["path"])).valid  # re-checked here, independently
    assert not list(logs.rglob("*.tmp"))


def test_a_failed_plan_is_checked_within_its_budget(bench_run, tmp_path):
    """A failure's partial path is checked within the task's own budget, and past it recorded
    as not checked; a claimed success is checked whole, whatever the budget."""
    _, logs, root = bench_run
    task = next(t for t in make_tasks(discover(root), logs, planner="bfs", seq_planner="prog-queue", rotation=False,
                                      seeds=[0], max_time=BUDGET_S, path_time=BenchConfig().path_time, device="cpu")
                if t.item.id == "two/peg0")
    success = read_plan(Path(task.plan_path))
    failure = json.loads(json.dumps(success))
    failure["status"] = failure["disassembly"][0]["status"] = "failure"
    assembly = load_assembly(task.item.path)
    out = {"plan_path": str(tmp_path / "seed0.plan.json"), "result_path": str(tmp_path / "seed0.result.json")}
    records = {}
    for name, plan, budget in (("late", failure, 0.0), ("roomy", failure, BUDGET_S), ("success", success, 0.0)):
        clear_caches()
        records[name] = record_plan(replace(task, max_time=budget, **out), plan, assembly, time.perf_counter())
    assert records["late"]["valid"] is None and not records["late"]["success"]
    assert "not checked within the task's budget (0 s)" in records["late"]["check_problems"][0]
    assert records["roomy"]["valid"] is True and not records["roomy"]["success"]
    assert records["success"]["valid"] is True and records["success"]["success"]
    assert read_result(out["result_path"]) == records["success"]


def test_rerun_on_the_same_logs_redoes_nothing(bench_run):
    _, logs, root = bench_run
    before = {p: p.stat().st_mtime_ns for p in logs.rglob("*.json")}
    again = run_bench(root, logs, seeds=[0], max_time=BUDGET_S, workers=2, progress=False)
    assert (again.total, again.ran, again.skipped, again.succeeded, again.errors) == (3, 0, 3, 2, 1)
    assert {p: p.stat().st_mtime_ns for p in logs.rglob("*.json")} == before


def test_resuming_with_other_settings_is_refused_and_writes_nothing(bench_run, tmp_path):
    _, logs, root = bench_run
    before = {p: p.stat().st_mtime_ns for p in logs.rglob("*")}
    with pytest.raises(InputError, match=r"holds 3 result\(s\) made with other settings .*grid_precision: float32 in the log vs float16"):
        run_bench(root, logs, seeds=[0], max_time=BUDGET_S, progress=False, grid_precision=GridPrecision.FLOAT16)
    with pytest.raises(InputError, match=rf"max_time: {BUDGET_S} in the log vs {2 * BUDGET_S}"):
        run_bench(root, logs, seeds=[0], max_time=2 * BUDGET_S, progress=False)
    assert {p: p.stat().st_mtime_ns for p in logs.rglob("*")} == before
    # a record of a version before the precision was written counts as float32; the thread count is free
    task = next(t for t in make_tasks(discover(root), logs, planner="bfs", seq_planner="prog-queue", rotation=False,
                                      seeds=[0], max_time=BUDGET_S, path_time=BenchConfig().path_time, device="cpu")
                if t.item.id == "two/peg0")
    record = read_result(task.result_path)
    assert settings_differ(task, record) == []
    older = tmp_path / "older.result.json"
    older.write_text(json.dumps({k: v for k, v in record.items() if k not in ("grid_precision", "path_time")}))
    assert read_result(older)["grid_precision"] == GridPrecision.FLOAT32
    assert settings_differ(task, read_result(older)) == []
    assert settings_differ(replace(task, cpu_threads=7), record) == []
    assert settings_differ(replace(task, grid_precision=GridPrecision.FLOAT16), record) == [
        "grid_precision: float32 in the log vs float16 now"]
    # planner overrides shape a result too; a record older than them was made with none
    assert settings_differ(replace(task, overrides=("sim.dead_zone_fraction=0",)), record) == [
        "overrides: [] in the log vs ['sim.dead_zone_fraction=0'] now"]
    older.write_text(json.dumps({k: v for k, v in record.items() if k != "overrides"}))
    assert settings_differ(task, read_result(older)) == []
    with pytest.raises(InputError, match="--set.*SimConfig has no field 'dead_zone'"):
        run_bench(root, logs, seeds=[0], max_time=BUDGET_S, progress=False, overrides=["sim.dead_zone=0.5"])
    assert {p: p.stat().st_mtime_ns for p in logs.rglob("*")} == before


def test_redo_errors_reruns_only_the_failed_tasks(tmp_path):
    root = _dataset(tmp_path / "data", 1, corrupt=True)
    logs = tmp_path / "logs"
    first = run_bench(root, logs, seeds=[0], max_time=BUDGET_S, progress=False)
    assert (first.ran, first.errors, first.succeeded) == (2, 1, 1)
    peg_in_hole().save(root / "two" / "broken")  # the user repairs the corrupt part file
    kept = logs / run_name("bfs", "prog-queue", False) / "two" / "peg0"
    stamps = {p: p.stat().st_mtime_ns for p in kept.iterdir()}
    plain = run_bench(root, logs, seeds=[0], max_time=BUDGET_S, progress=False)
    assert (plain.ran, plain.skipped, plain.errors) == (0, 2, 1)  # a plain resume keeps the error
    again = run_bench(root, logs, seeds=[0], max_time=BUDGET_S, progress=False, redo_errors=True)
    assert (again.ran, again.skipped, again.errors, again.succeeded) == (1, 1, 0, 2)
    assert {p: p.stat().st_mtime_ns for p in kept.iterdir()} == stamps  # the finished task was not redone
    repaired = {r["assembly"]: r for r in read_results(logs)}["two/broken"]
    assert repaired["success"] and repaired["error"] is None
    plan = read_plan(logs / run_name("bfs", "prog-queue", False) / "two" / "broken" / repaired["plan"])
    assert check_plan(plan, load_assembly(repaired["path"])).valid
    assert not list(logs.rglob("*.tmp"))


def test_killed_run_resumes_without_redoing_or_losing_results(tmp_path):
    root = _dataset(tmp_path / "data", 3)
    logs = tmp_path / "logs"
    cmd = [sys.executable, "-m", "asmwarp.cli", "bench", str(root), "--log-dir", str(logs), "--seeds", "0",
           "--max-time", str(BUDGET_S), "--workers", "1", "--device", "cpu"]
    proc = subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 300.0
    try:
        while not list(logs.rglob("*.result.json")) and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.2)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the run and its worker processes, mid-way
        proc.wait()
    first = list(logs.rglob("*.result.json"))
    assert 1 <= len(first) < 3, "the run should be killed after its first task"
    stamps = {p: p.stat().st_mtime_ns for p in first}
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    assert {p: p.stat().st_mtime_ns for p in first} == stamps  # the finished task was not redone
    records = read_results(logs)
    assert sorted(r["assembly"] for r in records) == ["two/peg0", "two/peg1", "two/peg2"]
    assert all(r["success"] for r in records)
    assert not list(logs.rglob("*.tmp"))


def _children(pid: int) -> dict[int, tuple[int, str]]:
    """pid -> (start time [clock ticks since boot], command line) of every child of ``pid``, from /proc."""
    found = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            cmd = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:  # it ended meanwhile
            continue
        if int(fields[1]) == pid:
            found[int(entry.name)] = (int(fields[19]), cmd)
    return found


def _running(pid: int, start: int) -> bool:
    """Whether process ``pid`` started at ``start`` still runs (a zombie has ended: it holds no memory)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return False
    return int(fields[19]) == start and fields[0] != "Z"


def _kill_parent_and_watch(proc: subprocess.Popen, workers: int, ready) -> tuple[dict, list[int]]:
    """Wait until ``proc`` has ``workers`` pool workers and ``ready()`` holds, SIGKILL ``proc`` alone,
    and return (its children before the kill, those still running ``ORPHAN_GRACE_S`` later). Then,
    whatever the outcome, SIGKILL to ``proc``'s whole session (started with ``start_new_session``),
    so that a failing test leaks no process."""
    try:
        deadline = time.monotonic() + 120.0
        while True:
            kids = _children(proc.pid)
            if sum("spawn_main" in cmd for _, cmd in kids.values()) >= workers and ready():
                break
            assert proc.poll() is None and time.monotonic() < deadline, "the run ended before its workers were seen"
            time.sleep(POLL_S)
        os.kill(proc.pid, signal.SIGKILL)  # the parent only: its workers are left to notice
        proc.wait()
        until = time.monotonic() + ORPHAN_GRACE_S
        while (left := [pid for pid, (start, _) in kids.items() if _running(pid, start)]) and time.monotonic() < until:
            time.sleep(POLL_S)
        return kids, left
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)


@LINUX_ONLY
def test_workers_end_with_a_killed_parent_and_the_resume_is_exact(tmp_path):
    """SIGKILL to ``asmwarp bench --workers 2`` mid-run: its workers and multiprocessing's resource
    tracker end within seconds, and the resume runs exactly the tasks that have no record."""
    root = tmp_path / "data"
    for k in range(3):  # identical copies, whose grids are cached here first: the tasks only plan
        peg_in_hole().save(root / "two" / f"peg{k}")
    Scene.build(load_assembly(root / "two" / "peg0"), device="cpu")
    logs = tmp_path / "logs"
    cmd = [sys.executable, "-m", "asmwarp.cli", "bench", str(root), "--log-dir", str(logs), "--seeds", "0",
           "--max-time", str(BUDGET_S), "--workers", "2", "--device", "cpu", "--no-progress"]
    proc = subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    kids, left = _kill_parent_and_watch(proc, 2, lambda: bool(list(logs.rglob("*.result.json"))))
    commands = [cmd for _, cmd in kids.values()]
    assert sum("spawn_main" in c for c in commands) == 2 and sum("resource_tracker" in c for c in commands) == 1
    assert left == [], f"still running {ORPHAN_GRACE_S} s after the parent's death: {[kids[p][1] for p in left]}"
    first = sorted(logs.rglob("*.result.json"))
    assert 1 <= len(first) < 3, "the run should be killed after its first task"
    stamps = {p: p.stat().st_mtime_ns for p in [*first, *logs.rglob("*.plan.json")]}
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    assert f"3 task(s): {3 - len(first)} run now, {len(first)} already done; 3 succeeded" in done.stdout
    assert {p: p.stat().st_mtime_ns for p in stamps} == stamps  # no record or plan of the killed run was redone
    records = read_results(logs)
    assert sorted(r["assembly"] for r in records) == ["two/peg0", "two/peg1", "two/peg2"]  # one each
    run = logs / run_name("bfs", "prog-queue", False)
    assert sorted(p.relative_to(run).as_posix() for p in run.rglob("*.plan.json")) == [
        f"two/peg{k}/seed0.plan.json" for k in range(3)]
    assert all(r["success"] for r in records)  # each re-checked by the independent checker in its task
    assert not list(logs.rglob("*.tmp"))


BUSY_TASK = """
import os, time
from pathlib import Path

def work(folder):
    Path(folder, str(os.getpid())).touch()  # past the initializer, in a task
    time.sleep(600)
"""
"""A task that says which worker runs it, then keeps it busy."""
PORTABLE_PARENT = """
import multiprocessing, os, sys, time
from concurrent.futures import ProcessPoolExecutor

sys.path.insert(0, sys.argv[1])  # the workers get the parent's sys.path
from asmwarp.workers import die_with_parent
from busy import work

pool = ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("spawn"), initializer=die_with_parent,
                           initargs=(os.getpid(), False))
futures = [pool.submit(work, sys.argv[2]) for _ in range(2)]
time.sleep(600)
"""
"""A pool parent whose workers have only the portable watch (no Linux death signal)."""


@LINUX_ONLY
def test_the_portable_parent_watch_alone_ends_the_workers(tmp_path):
    """Without the Linux death signal, the worker's thread on multiprocessing's parent sentinel ends
    it: the mechanism other platforms rely on."""
    (tmp_path / "busy.py").write_text(BUSY_TASK)
    started = tmp_path / "started"
    started.mkdir()
    proc = subprocess.Popen([sys.executable, "-c", PORTABLE_PARENT, str(tmp_path), str(started)],
                            start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    kids, left = _kill_parent_and_watch(proc, 2, lambda: len(list(started.iterdir())) == 2)
    workers = {pid for pid, (_, cmd) in kids.items() if "spawn_main" in cmd}
    assert {int(p.name) for p in started.iterdir()} == workers  # both were in a task when the parent died
    assert left == [], f"still running {ORPHAN_GRACE_S} s after the parent's death: {[kids[p][1] for p in left]}"


def test_ray_executor_runs_the_same_tasks(tmp_path):
    """Ray tasks plan and check like local ones, with the run's settings (here half-precision
    grids) carried to the worker processes."""
    pytest.importorskip("ray")
    root = _dataset(tmp_path / "data", 1)
    logs = tmp_path / "logs"
    summary = run_bench(root, logs, seeds=[0, 1], max_time=BUDGET_S, executor="ray", progress=False,
                        grid_precision=GridPrecision.FLOAT16)
    import ray

    ray.shutdown()
    assert (summary.ran, summary.succeeded, summary.errors) == (2, 2, 0)
    records = read_results(logs)
    assert [r["seed"] for r in records] == [0, 1]
    for r in records:
        plan = read_plan(logs / run_name("bfs", "prog-queue", False) / r["assembly"] / r["plan"])
        assert plan["config"]["sim"]["grid_precision"] == GridPrecision.FLOAT16
        assert check_plan(plan, load_assembly(r["path"])).valid


def _record(**kw) -> dict:
    base = {"schema": RESULT_SCHEMA, "assembly": "a", "path": "/x", "kind": "two-part", "category": "two-part",
            "parts": 2, "planner": "bfs", "seq_planner": "prog-queue", "rotation": False, "seed": 0,
            "max_time": 1.0, "device": "cpu", "plan": "seed0.plan.json", "status": "success", "valid": True,
            "success": True, "removed": 1, "time_s": 1.0, "check_s": 0.1, "wall_s": 1.2, "check_problems": [],
            "error": None}
    return {**base, **kw}


def test_tables_in_the_paper_layout():
    records = [
        _record(assembly="p0"), _record(assembly="p1", success=False, status="timeout"),
        # a plan that claimed success but failed the check counts as a failure
        _record(assembly="p2", valid=False, success=False),
        _record(assembly="s0", kind="rotational", category="screw"),
        _record(assembly="z0", kind="rotational", category="puzzle", success=False, status="failure"),
        _record(assembly="m0", kind="multi-part", category="multi-part", parts=5, removed=4, time_s=8.0),
        _record(assembly="m1", kind="multi-part", category="multi-part", parts=12, removed=11, time_s=33.0),
        _record(assembly="m2", kind="multi-part", category="multi-part", parts=60, removed=20, time_s=99.0,
                success=False, status="timeout"),
        _record(assembly="p0", planner="rrt", seq_planner="queue", time_s=3.0, success=False, status="timeout"),
    ]
    t2, t3, t4 = tables(records)
    rows2 = dict(t2.rows)
    assert t2.columns == ["Two-Part", "Screw", "Puzzle", "Others", "Rotational"]
    np.testing.assert_allclose(rows2["Ours"][:3], [100 / 3, 100.0, 0.0])
    assert rows2["Ours"][3] is None and rows2["Ours"][4] == pytest.approx(50.0)
    assert rows2["RRT"][0] == 0.0
    rows3, rows4 = dict(t3.rows), dict(t4.rows)
    assert rows3["Ours (Prog. BFS)"] == [100.0, 100.0, 0.0, pytest.approx(200 / 3)]
    assert rows4["Ours (Prog. BFS)"] == [pytest.approx(2.0), pytest.approx(3.0), None, pytest.approx(2.5)]
    assert dict(t3.counts)["Ours (Prog. BFS)"] == [1, 1, 1, 3]
    assert "| Ours | 33.3 | 100.0 | 0.0 | - | 50.0 |" in t2.markdown()
    assert method_name(_record(parts=5, seq_planner="queue")) == "Ours (Full BFS, queue)"


def test_report_files(bench_run, tmp_path):
    _, logs, _ = bench_run
    written = {p.name: p for p in write_report(logs, tmp_path)}
    assert sorted(written) == ["report.md", "results.csv", "success_vs_budget.png", "table2.csv", "table3.csv",
                               "table4.csv", "time_per_part.png"]
    md = written["report.md"].read_text()
    assert "| Ours | 66.7 |" in md  # two pegs of three assemblies succeeded; the broken one raised
    assert "1 raised" in md
    rows = written["results.csv"].read_text().splitlines()
    assert len(rows) == 4 and rows[0].startswith("run,method,assembly")
    from PIL import Image

    for name in ("success_vs_budget.png", "time_per_part.png"):
        with Image.open(written[name]) as im:
            assert im.format == "PNG" and im.size[0] > 100
    with pytest.raises(InputError, match="no benchmark result"):
        write_report(tmp_path / "nothing-here")


def test_unreadable_record_means_not_done(tmp_path):
    path = tmp_path / "seed0.result.json"
    path.write_text("{ half")
    assert read_result(path) is None
    path.write_text(json.dumps({"schema": "something-else"}))
    assert read_result(path) is None


def test_batched_executor_writes_the_plans_the_local_one_writes(bench_run, tmp_path):
    """The batched executor (``asmwarp.batched``: every two-part search in one shared batch of
    worlds, loading, candidate checks, plan checks and writes in worker processes) leaves, for
    every task, the plan the local executor leaves: on the CPU the same statuses, actions and
    frames bit for bit. The corrupt assembly is recorded with its error, naming its file, and
    the run goes on; a three-part assembly (a sequence) runs whole in a worker."""
    import shutil

    from asmwarp.fixtures import stack

    _, local_logs, root = bench_run
    data = tmp_path / "data"
    shutil.copytree(root, data)
    stack(layers=3).save(data / "multi" / "stack3")
    logs = tmp_path / "logs"
    summary = run_bench(data, logs, seeds=[0], max_time=BUDGET_S, workers=2, progress=False, executor="batched",
                        device="cpu")
    assert (summary.total, summary.ran, summary.errors, summary.succeeded) == (4, 4, 1, 3)
    records = {r["assembly"]: r for r in read_results(logs)}
    assert "peg.obj" in records["two/broken"]["error"] and records["two/broken"]["status"] == "error"
    run = run_name("bfs", "prog-queue", False)
    assert not (logs / run / "two" / "broken" / "seed0.plan.json").exists()
    for aid in ("two/peg0", "two/peg1"):
        mine, theirs = read_plan(logs / run / aid / "seed0.plan.json"), read_plan(local_logs / run / aid / "seed0.plan.json")
        assert records[aid]["success"] and records[aid]["valid"]
        assert mine["status"] == theirs["status"] == "success"
        for a, b in zip(mine["disassembly"], theirs["disassembly"], strict=True):
            assert (a["parts"], a["status"], a["actions"], a["times"]) == (b["parts"], b["status"], b["actions"], b["times"])
            assert np.array_equal(np.asarray([list(f.values()) for f in a["frames"]]),
                                  np.asarray([list(f.values()) for f in b["frames"]]))
    stack3 = records["multi/stack3"]
    assert stack3["success"] and stack3["removed"] == 2
    assert check_plan(read_plan(logs / run / "multi" / "stack3" / "seed0.plan.json"), load_assembly(stack3["path"])).valid
    assert not list(logs.rglob("*.tmp"))


def test_batched_executor_in_device_processes_writes_the_same_plans(bench_run, tmp_path):
    """Sharded (``BenchConfig.batched_shards``): the tasks dealt to two device processes, each
    with its own batch and worker process, leave the local executor's plans bit for bit."""
    import shutil

    _, local_logs, root = bench_run
    data = tmp_path / "data"
    for k in range(2):
        shutil.copytree(root / "two" / f"peg{k}", data / "two" / f"peg{k}")
    logs = tmp_path / "logs"
    summary = run_bench(data, logs, seeds=[0], max_time=BUDGET_S, workers=2, progress=False, executor="batched",
                        device="cpu", config=BenchConfig(batched_shards=2))
    assert (summary.total, summary.errors, summary.succeeded) == (2, 0, 2)
    assert summary.stages["simulate"] > 0.0  # both device processes reported their stages
    run = run_name("bfs", "prog-queue", False)
    for aid in ("two/peg0", "two/peg1"):
        mine, theirs = read_plan(logs / run / aid / "seed0.plan.json"), read_plan(local_logs / run / aid / "seed0.plan.json")
        for a, b in zip(mine["disassembly"], theirs["disassembly"], strict=True):
            assert (a["parts"], a["status"], a["actions"], a["times"]) == (b["parts"], b["status"], b["actions"], b["times"])
            assert np.array_equal(np.asarray([list(f.values()) for f in a["frames"]]),
                                  np.asarray([list(f.values()) for f in b["frames"]]))


def test_a_batched_worker_that_dies_is_started_afresh():
    """The batched executor's lane whose process dies fails what it held (the run records those
    tasks as errors) and runs its next task in a fresh process."""
    from concurrent.futures.process import BrokenProcessPool

    from asmwarp.batched import Lanes

    lanes = Lanes(1)
    try:
        first = lanes.submit(0, os.getpid).result(timeout=BUDGET_S)
        with pytest.raises(BrokenProcessPool):
            lanes.submit(0, os._exit, 3).result(timeout=BUDGET_S)
        second = lanes.submit(0, os.getpid).result(timeout=BUDGET_S)
        assert second not in (first, os.getpid())
    finally:
        lanes.shutdown()

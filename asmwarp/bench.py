"""Batched benchmark runs over a dataset: one task per assembly x seed, on local processes or Ray.

A *dataset* is a folder whose sub-folders (at any depth) are assemblies in the paper's layout:
one mesh per part, file stem = part id. A generated dataset (``asmwarp.dataset``) and
``../shared/data`` add a ``truth.json`` per assembly that gives its kind and category; the
paper's own data has none, so an assembly of two parts counts as 'two-part' and a larger one as
'multi-part'.

Log folder layout (every file written atomically)::

    LOGS/<run>/<assembly id>/seed<N>.plan.json     the plan (schema asmwarp.plan/1)
    LOGS/<run>/<assembly id>/seed<N>.result.json   the task's record (schema asmwarp.bench-result/1)

``<run>`` names the planner, the sequence planner and rotation (for example ``bfs+prog-queue``
or ``rrt+rot``), and ``<assembly id>`` is the assembly's folder relative to the dataset. The
result record is written last, after the plan has been re-checked by the independent checker,
so it marks a finished task: a run that is killed and started again on the same log folder
skips every task that has one and redoes the rest. A task that raises is recorded with its
error (``status: error``) and the run goes on; a resume with ``redo_errors`` runs such tasks
again (after the input was repaired, say) and keeps every other record. A record also holds the
settings that shape its result (``RESUME_SETTINGS``: budgets, device, open meshes, grid
precision); resuming a log with other settings is refused, so one run's table never mixes two
configurations.

Executors: ``local`` runs tasks on a pool of spawned processes (a worker that dies takes only
its own task with it: the pool is rebuilt and the task recorded as an error; a worker whose
parent dies, even by SIGKILL, ends too: see ``die_with_parent``); ``ray`` submits
the same task function to a Ray cluster (``ray.init(address=...)``), asking for a GPU per task
when the device is CUDA.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import time
import traceback
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Sequence

from asmwarp.config import (
    BenchConfig,
    GridPrecision,
    PlanConfig,
    SearchConfig,
    SequenceConfig,
    SequencePlanner,
    SimConfig,
    apply_overrides,
)
from asmwarp.config import cpu_threads as resolve_threads
from asmwarp.io import TEMP_SUFFIX
from asmwarp.status import OK_STATUSES, PLAN_OK_STATUSES, Status
from asmwarp.workers import die_with_parent

RESULT_SCHEMA = "asmwarp.bench-result/1"
ROTATION_CATEGORIES = {"screw": "screw", "puzzle": "puzzle", "others": "others", "general": "others"}
"""A truth category -> the paper's rotational category (Table 2); ../shared/data says 'general'
for the paper's 'others'."""
NOT_PART_FORMATS = frozenset({"zip", "bz2", "tar.gz", "tar.bz2", "xyz", "dxf"})
"""trimesh formats that are archives, point clouds or drawings, never a part's solid."""
TWO_PART, ROTATIONAL, MULTI_PART = "two-part", "rotational", "multi-part"
RESUME_SETTINGS = ("max_time", "path_time", "device", "allow_open", "grid_precision", "overrides")
"""Task fields that shape a result: a resumed record must match the run in each (see ``run_bench``)."""
RESUME_DEFAULTS = {"grid_precision": GridPrecision.FLOAT32, "overrides": []}
"""What a record written before the field existed was made with."""
@dataclass(frozen=True)
class Item:
    """One assembly of a dataset."""

    id: str
    """Folder relative to the dataset root, '/'-separated."""
    path: str
    """Absolute folder path."""
    kind: str
    """'two-part', 'rotational' or 'multi-part'."""
    category: str
    """The truth's category (for example 'screw'), else the kind."""
    parts: int
    """Part count [-]."""


@dataclass(frozen=True)
class Task:
    """One plan to make: an assembly, a planner and a seed."""

    item: Item
    planner: str
    seq_planner: str
    rotation: bool
    seed: int
    max_time: float
    """Budget [s]: the path budget of a two-part or rotational assembly, the sequence budget of a
    multi-part one."""
    path_time: float
    """Budget of one path search inside a sequence [s]."""
    device: str
    allow_open: bool
    """Accept meshes that are not watertight (real data before ``asmwarp prepare``)."""
    plan_path: str
    result_path: str
    cpu_threads: int = 0
    """Host threads of the task's CPU planning steps and SDF builds (``SimConfig.cpu_threads``): a local run
    gives each of its worker processes an equal share of the cores, a Ray task the one CPU it asks for."""
    grid_precision: str = GridPrecision.FLOAT32
    """Storage of the task's SDF grids in its planning steps (``SimConfig.grid_precision``)."""
    overrides: tuple[str, ...] = ()
    """``SECTION.FIELD=VALUE`` changes to the planner's configuration (``asmwarp.config.apply_overrides``);
    the independent check after the plan keeps the defaults."""


def run_name(planner: str, seq_planner: str, rotation: bool) -> str:
    """The log sub-folder of a planner configuration, for example 'bfs+prog-queue+rot'."""
    return "+".join([planner, seq_planner] + (["rot"] if rotation else []))


def _mesh_files(folder: Path, formats: set[str]) -> list[Path]:
    return [f for f in folder.iterdir() if f.is_file() and f.suffix.lower().lstrip(".") in formats]


def discover(dataset: str | os.PathLike) -> list[Item]:
    """Every assembly folder under ``dataset``, sorted by id.

    Raises:
        InputError: the folder does not exist or holds no assembly.
    """
    import trimesh

    from asmwarp.assembly import InputError

    formats = set(trimesh.available_formats()) - NOT_PART_FORMATS
    root = Path(dataset).resolve()
    if not root.is_dir():
        raise InputError(root, "is not a folder")
    items = []
    for folder in sorted(p for p in [root, *root.rglob("*")] if p.is_dir()):
        rel = folder.relative_to(root)
        if any(part.startswith(".") for part in rel.parts):  # temporary and hidden folders
            continue
        meshes = _mesh_files(folder, formats)
        if not meshes:
            continue
        truth = _truth(folder)
        n = len(meshes)
        category = ROTATION_CATEGORIES.get(truth.get("category"))
        if category is not None:  # ../shared/data files a rotational pair as two-part + category
            kind = ROTATIONAL
        else:
            kind = truth.get("kind") or (TWO_PART if n == 2 else MULTI_PART)
            category = truth.get("category") or kind
        items.append(Item(id=rel.as_posix() if rel.parts else root.name, path=str(folder), kind=kind,
                          category=category, parts=n))
    if not items:
        raise InputError(root, "holds no assembly folder (no mesh files found)")
    return items


def _truth(folder: Path) -> dict:
    """The assembly's truth (``asmwarp.dataset.read_truth``); an unreadable one is ignored here,
    so that one bad file never stops a run (the assembly is then classed by its part count)."""
    from asmwarp.assembly import InputError
    from asmwarp.dataset import read_truth

    try:
        return read_truth(folder) or {}
    except InputError:
        return {}


def size_class(parts: int, config: BenchConfig = BenchConfig()) -> str:
    """The paper's multi-part size class (§6.3): 'small' (3-9), 'medium' (10-49), 'large' (50+)."""
    if parts < config.medium_parts:
        return "small"
    if parts < config.large_parts:
        return "medium"
    return "large"


def budget_of(item: Item, config: BenchConfig = BenchConfig()) -> float:
    """The paper's budget for an assembly of this kind [s] (§6.2, §6.3)."""
    if item.kind == ROTATIONAL:
        return config.rotational_time
    if item.parts == 2:
        return config.two_part_time
    return config.sequence_time


def make_tasks(items: list[Item], log_dir: str | os.PathLike, *, planner: str, seq_planner: str,
               rotation: bool, seeds: list[int], max_time: float | None, path_time: float, device: str,
               allow_open: bool = False, config: BenchConfig = BenchConfig()) -> list[Task]:
    """One task per item and seed, with its output paths under ``log_dir``.

    Args:
        max_time: one budget for every task [s]; None gives each the paper's (``budget_of``).
        path_time: budget of one path search inside a sequence [s] (capped at the task's budget).
    """
    run = Path(log_dir).resolve() / run_name(planner, seq_planner, rotation)
    tasks = []
    for item in items:
        budget = budget_of(item, config) if max_time is None else max_time
        # a rotational assembly is planned with torques whatever the flag (paper Table 2, right)
        turn = rotation or item.kind == ROTATIONAL
        for seed in seeds:
            stem = run / item.id / f"seed{seed}"
            tasks.append(Task(item=item, planner=planner, seq_planner=seq_planner, rotation=turn, seed=seed,
                              max_time=budget, path_time=min(path_time, budget), device=device, allow_open=allow_open,
                              plan_path=f"{stem}.plan.json", result_path=f"{stem}.result.json"))
    return tasks


def read_result(path: str | os.PathLike) -> dict | None:
    """A task's result record, or None when it is missing or unreadable (the task is redone).

    A record written before a setting of ``RESUME_DEFAULTS`` existed gets that default.
    """
    try:
        record = json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None
    if not isinstance(record, dict) or record.get("schema") != RESULT_SCHEMA:
        return None
    return {**RESUME_DEFAULTS, **record}  # a record older than a setting says what it was made with


def _record(task: Task, **fields) -> dict:
    item = task.item
    return {
        "schema": RESULT_SCHEMA, "assembly": item.id, "path": item.path, "kind": item.kind,
        "category": item.category, "parts": item.parts, "planner": task.planner, "seq_planner": task.seq_planner,
        "rotation": task.rotation, "seed": task.seed, **{key: _setting(task, key) for key in RESUME_SETTINGS},
        "plan": Path(task.plan_path).name, **fields,
    }


def run_task(task: Task) -> dict:
    """Plan, write and re-check one assembly; return (and write) its result record.

    Runs in a worker process. Every exception is caught and recorded, so one bad assembly never
    stops a run; only the death of the process itself escapes (the executor records it).
    """
    import numpy as np
    import warp as wp

    from asmwarp.assembly import load_assembly
    from asmwarp.check import check_plan
    from asmwarp.io import atomic_write_json
    from asmwarp.sequence import plan_assembly

    wp.config.log_level = wp.LOG_ERROR  # a worker's module-load lines would drown the progress bar
    t0 = time.perf_counter()
    try:
        assembly = load_assembly(task.item.path, allow_open=task.allow_open)
        two_part = len(assembly.parts) == 2
        config, seq = apply_overrides(
            task.overrides,
            PlanConfig(sim=SimConfig(cpu_threads=task.cpu_threads, grid_precision=task.grid_precision),
                       search=SearchConfig(max_time=task.max_time if two_part else task.path_time)),
            SequenceConfig(path_time=task.path_time, sequence_time=task.max_time))
        plan = plan_assembly(assembly, planner=task.planner, seq_planner=task.seq_planner, rotation=task.rotation,
                             config=config, seq=seq, rng=np.random.default_rng(task.seed), seed=task.seed,
                             device=task.device, assemble=False)
        atomic_write_json(task.plan_path, plan)
        report = check_plan(plan, assembly)
        removed = sum(len(s["parts"]) for s in plan["disassembly"] if s["status"] in OK_STATUSES)
        record = _record(
            task, status=plan["status"], valid=report.valid, success=plan["status"] in PLAN_OK_STATUSES and report.valid,
            removed=removed, time_s=plan["time_s"], check_s=report.time_s, wall_s=time.perf_counter() - t0,
            check_problems=report.problems[:5], error=None,
        )
    except Exception as exc:  # recorded, and the run goes on (see the module docstring)
        record = error_record(task, f"{type(exc).__name__}: {exc}", traceback.format_exc(),
                              wall_s=time.perf_counter() - t0)
    _write_record(task, record)
    return record


def error_record(task: Task, error: str, trace: str = "", *, wall_s: float = 0.0) -> dict:
    """The record of a task that raised or whose worker died."""
    return _record(task, status=Status.ERROR, valid=False, success=False, removed=0, time_s=wall_s, check_s=0.0,
                   wall_s=wall_s, check_problems=[], error=error, traceback=trace)


class Progress:
    """A progress bar (tqdm) of done, failed and running tasks, with the ETA."""

    def __init__(self, total: int, done: int, failed: int, *, enabled: bool = True):
        from tqdm import tqdm

        self.done, self.failed, self.running = done, failed, 0
        self.bar = tqdm(total=total, initial=done, unit="task", disable=not enabled, dynamic_ncols=True)
        self._show()

    def _show(self) -> None:
        self.bar.set_postfix(done=self.done, failed=self.failed, running=self.running, refresh=True)

    def started(self, n: int = 1) -> None:
        self.running += n
        self._show()

    def finished(self, record: dict) -> None:
        self.running -= 1
        self.done += 1
        self.failed += not record["success"]
        self.bar.update(1)
        self._show()

    def close(self) -> None:
        self.bar.close()


@dataclass
class BenchSummary:
    """What a ``run_bench`` call did."""

    total: int
    """Tasks in the run [-]."""
    skipped: int
    """Tasks already finished by an earlier run on the same log folder [-]."""
    ran: int
    """Tasks run now [-]."""
    succeeded: int
    """Tasks (old and new) whose plan succeeded and passed the check [-]."""
    errors: int
    """Tasks (old and new) that raised or whose worker died [-]."""
    time_s: float
    """Wall-clock time of this call [s]."""

    def to_dict(self) -> dict:
        return asdict(self)


def _clean_temporaries(log_dir: Path) -> None:
    """Remove temporary files a killed run left behind (``atomic_write_bytes``'s '.NAME.*.tmp')."""
    for tmp in log_dir.rglob(f".*{TEMP_SUFFIX}"):
        tmp.unlink(missing_ok=True)


def _pool_run(tasks: list[Task], width: int, progress: Progress, records: list[dict]) -> tuple[list[Task], list[Task]]:
    """Run tasks on a pool of ``width`` spawned processes (Warp and fork do not mix).

    Every worker ends when this process dies (``die_with_parent``).

    Returns:
        (lost, unstarted): the tasks that were running when a worker died, and those not yet
        submitted; both empty when the pool ran to the end.
    """
    queue = list(tasks)
    running: dict = {}
    with ProcessPoolExecutor(max_workers=width, mp_context=multiprocessing.get_context("spawn"),
                             initializer=die_with_parent, initargs=(os.getpid(),)) as pool:
        while queue or running:
            while queue and len(running) < width:
                task = queue.pop(0)
                running[pool.submit(run_task, task)] = task
                progress.started()
            finished, _ = wait(running, return_when=FIRST_COMPLETED)
            for fut in finished:
                try:
                    record = fut.result()
                except BrokenProcessPool:
                    lost = list(running.values())
                    progress.started(-len(lost))
                    return lost, queue
                running.pop(fut)
                records.append(record)
                progress.finished(record)
    return [], []


def _run_local(todo: list[Task], workers: int, progress: Progress) -> list[dict]:
    """Tasks on local processes. When a worker dies, every task it pool was running is re-run
    alone, so that only the task that kills its process is recorded as an error."""
    records: list[dict] = []
    queue, suspects = list(todo), []
    while queue or suspects:
        if suspects:
            task = suspects.pop(0)
            lost, _ = _pool_run([task], 1, progress, records)
            if lost:
                record = error_record(task, "the worker process died while planning this assembly")
                _write_record(task, record)
                records.append(record)
                progress.started()
                progress.finished(record)
            continue
        lost, queue = _pool_run(queue, workers, progress, records)
        suspects.extend(lost)
    return records


def _write_record(task: Task, record: dict) -> None:
    from asmwarp.io import atomic_write_json

    atomic_write_json(task.result_path, record)


def _run_ray(todo: list[Task], progress: Progress, *, address: str | None, config: BenchConfig) -> list[dict]:
    import ray

    if not ray.is_initialized():
        ray.init(address=address, include_dashboard=False, log_to_driver=False,
                 num_cpus=None if address else config.ray_local_cpus)
    gpus = config.ray_gpus_per_task if any(t.device.startswith("cuda") for t in todo) else 0
    remote = ray.remote(num_cpus=1, num_gpus=gpus, max_retries=config.worker_retries)(run_task)
    pending = {}
    for task in todo:
        pending[remote.remote(task)] = task
        progress.started()
    records = []
    while pending:
        ready, _ = ray.wait(list(pending), num_returns=1)
        for ref in ready:
            task = pending.pop(ref)
            try:
                record = ray.get(ref)
            except ray.exceptions.RayError as exc:  # the worker died, retries spent
                record = error_record(task, f"ray task failed: {type(exc).__name__}: {exc}")
                _write_record(task, record)
            records.append(record)
            progress.finished(record)
    return records


def _refuse_bad_settings(planner: str, seq_planner: str, executor: str, grid_precision: str,
                        overrides: Sequence[str]) -> None:
    """Raise InputError for an unknown planner, sequence planner, executor or grid precision, or a
    bad ``SECTION.FIELD=VALUE`` override, before anything runs."""
    from asmwarp.assembly import InputError
    from asmwarp.planners import PLANNERS

    if planner not in PLANNERS:
        raise InputError(f"--planner {planner}", f"is not a planner (have: {', '.join(PLANNERS)})")
    if seq_planner not in SequencePlanner.values():
        have = ", ".join(SequencePlanner.values())
        raise InputError(f"--seq-planner {seq_planner}", f"is not a sequence planner (have: {have})")
    if executor not in ("local", "ray"):
        raise InputError(f"--executor {executor}", "must be 'local' or 'ray'")
    if grid_precision not in GridPrecision.values():
        raise InputError(f"--grid-precision {grid_precision}", f"is not a grid precision (have: {', '.join(GridPrecision.values())})")
    try:
        apply_overrides(overrides, PlanConfig(), SequenceConfig())
    except ValueError as exc:
        raise InputError("--set", str(exc)) from None


def run_bench(dataset: str | os.PathLike, log_dir: str | os.PathLike, *, planner: str = "bfs",
              seq_planner: str = SequencePlanner.PROG_QUEUE, rotation: bool = False, seeds: list[int] = (0,),
              max_time: float | None = None, device: str = "cpu",
              workers: int = 1, executor: str = "local", ray_address: str | None = None,
              progress: bool = True, allow_open: bool = False, config: BenchConfig = BenchConfig(),
              cpu_threads: int | None = None, grid_precision: str = GridPrecision.FLOAT32,
              redo_errors: bool = False, overrides: Sequence[str] = ()) -> BenchSummary:
    """Plan every assembly of a dataset with one planner and several seeds; resumable.

    Args:
        dataset: a folder of assembly folders (see ``discover``).
        log_dir: where plans and result records go (see the module docstring).
        planner: the path planner (``asmwarp.planners.PLANNERS``).
        seq_planner: the sequence planner for assemblies of three parts or more.
        rotation: allow torques after forces have failed (always on for rotational assemblies).
        seeds: one task per assembly and seed.
        max_time: one budget for every task [s]; default the per-kind budgets of ``config``.
        device: Warp device of every task.
        workers: local processes at once.
        executor: 'local' or 'ray'.
        ray_address: a Ray cluster's address; default a local Ray instance.
        progress: show the progress bar.
        allow_open: accept meshes that are not watertight.
        config: budgets per kind (the paper's by default), size classes, Ray resources.
        cpu_threads: host threads of each CPU plan (``SimConfig.cpu_threads``); None shares the
            cores out: ``workers`` local processes get cores // workers each, a Ray task 1.
        grid_precision: storage of every plan's SDF grids (``SimConfig.grid_precision``).
        redo_errors: run the tasks whose record is an error again, replacing those records.
        overrides: ``SECTION.FIELD=VALUE`` changes to every planner's configuration
            (``asmwarp.config.apply_overrides``); the check after each plan keeps the defaults.

    Raises:
        InputError: a bad planner, executor, precision or override, or a log folder holding results made
            with other ``RESUME_SETTINGS`` (nothing is run or written then; with ``redo_errors``
            an error record, which is replaced anyway, is not held to them). The thread count is
            not one of them: it changes a plan's time, never the plan.

    Returns:
        A BenchSummary. Results are in the log folder; ``asmwarp.report`` tabulates them.
    """
    _refuse_bad_settings(planner, seq_planner, executor, grid_precision, overrides)
    t0 = time.perf_counter()
    log = Path(log_dir)
    items = discover(dataset)
    tasks = make_tasks(items, log, planner=planner, seq_planner=seq_planner, rotation=rotation, seeds=list(seeds),
                       max_time=max_time, path_time=config.path_time, device=device, allow_open=allow_open,
                       config=config)
    # share the cores out: W local workers get cores // W threads each, a Ray task its one CPU
    threads = cpu_threads if cpu_threads is not None else (
        1 if executor == "ray" else max(1, resolve_threads(0) // max(1, workers)))
    tasks = [replace(t, cpu_threads=threads, grid_precision=grid_precision, overrides=tuple(overrides)) for t in tasks]
    old = {t.result_path: read_result(t.result_path) for t in tasks}
    if redo_errors:  # a record to replace is as good as none
        old = {path: None if r is not None and r["status"] == Status.ERROR else r for path, r in old.items()}
    _refuse_other_settings(log, tasks, old)
    log.mkdir(parents=True, exist_ok=True)
    _clean_temporaries(log)
    todo = [t for t in tasks if old[t.result_path] is None]
    done = [r for r in old.values() if r is not None]
    bar = Progress(len(tasks), len(done), sum(not r["success"] for r in done), enabled=progress)
    try:
        if executor == "ray":
            new = _run_ray(todo, bar, address=ray_address, config=config) if todo else []
        else:
            new = _run_local(todo, max(1, workers), bar) if todo else []
    finally:
        bar.close()
    every = done + new
    return BenchSummary(total=len(tasks), skipped=len(done), ran=len(new), succeeded=sum(r["success"] for r in every),
                        errors=sum(r["status"] == Status.ERROR for r in every), time_s=time.perf_counter() - t0)


def settings_differ(task: Task, record: dict) -> list[str]:
    """The ``RESUME_SETTINGS`` in which a result record differs from its task, as 'name: record vs run'.

    A setting the record lacks (one written by an older version, and not in ``RESUME_DEFAULTS``,
    which ``read_result`` fills in) counts as matching.
    """
    return [f"{key}: {record[key]} in the log vs {_setting(task, key)} now" for key in RESUME_SETTINGS
            if record.get(key, _setting(task, key)) != _setting(task, key)]


def _setting(task: Task, key: str):
    """A task's setting as its JSON record holds it (a tuple as a list)."""
    value = getattr(task, key)
    return list(value) if isinstance(value, tuple) else value


def _refuse_other_settings(log: Path, tasks: list[Task], old: dict[str, dict | None]) -> None:
    from asmwarp.assembly import InputError

    clash = [(t, diff) for t in tasks if (r := old[t.result_path]) is not None and (diff := settings_differ(t, r))]
    if clash:
        task, diff = clash[0]
        raise InputError(log, f"holds {len(clash)} result(s) made with other settings (first {task.item.id} seed "
                              f"{task.seed}: {'; '.join(diff)}); resume with those settings or use a new --log-dir")


def read_results(log_dir: str | os.PathLike) -> list[dict]:
    """Every result record under a log folder (any run), sorted by run, assembly and seed."""
    records = [r for p in sorted(Path(log_dir).rglob("*.result.json")) if (r := read_result(p)) is not None]
    return sorted(records, key=lambda r: (run_name(r["planner"], r["seq_planner"], r["rotation"]),
                                          r["assembly"], r["seed"]))

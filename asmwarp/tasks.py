"""One task of ``asmwarp bench``: an assembly, a planner and a seed, what it plans and the record
it leaves (schema asmwarp.bench-result/1). Every executor (``asmwarp.bench``'s local processes
and Ray, ``asmwarp.batched``'s shared device batch) runs a task to the same files: its plan,
then its record, written last, after the plan has been re-checked by the independent checker."""

from __future__ import annotations

import json
import os
import time
import traceback
from dataclasses import dataclass
from pathlib import Path

from asmwarp.config import GridPrecision, PlanConfig, SearchConfig, SequenceConfig, SimConfig
from asmwarp.overrides import apply_overrides
from asmwarp.status import OK_STATUSES, PLAN_OK_STATUSES, Status

RESULT_SCHEMA = "asmwarp.bench-result/1"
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
    """``SECTION.FIELD=VALUE`` changes to the planner's configuration (``asmwarp.overrides.apply_overrides``);
    the independent check after the plan keeps the defaults."""


def run_name(planner: str, seq_planner: str, rotation: bool) -> str:
    """The log sub-folder of a planner configuration, for example 'bfs+prog-queue+rot'."""
    return "+".join([planner, seq_planner] + (["rot"] if rotation else []))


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


def task_record(task: Task, **fields) -> dict:
    """The record of a task with the fields of its outcome: the task's assembly, planner, seed and
    ``RESUME_SETTINGS``, and ``fields``."""
    item = task.item
    return {
        "schema": RESULT_SCHEMA, "assembly": item.id, "path": item.path, "kind": item.kind,
        "category": item.category, "parts": item.parts, "planner": task.planner, "seq_planner": task.seq_planner,
        "rotation": task.rotation, "seed": task.seed, **{key: task_setting(task, key) for key in RESUME_SETTINGS},
        "plan": Path(task.plan_path).name, **fields,
    }


def plan_configs(task: Task, two_part: bool) -> tuple[PlanConfig, SequenceConfig]:
    """The planner's configuration of a task: its threads, grid precision and budgets (the path
    budget of a two-part assembly is its whole budget), then its overrides."""
    sim = SimConfig(cpu_threads=task.cpu_threads, grid_precision=task.grid_precision)
    return apply_overrides(task.overrides,
                           PlanConfig(sim=sim, search=SearchConfig(max_time=task.max_time if two_part else task.path_time)),
                           SequenceConfig(path_time=task.path_time, sequence_time=task.max_time))


def run_task(task: Task) -> dict:
    """Plan, write and re-check one assembly; return (and write) its result record.

    Runs in a worker process. Every exception is caught and recorded, so one bad assembly never
    stops a run; only the death of the process itself escapes (the executor records it).
    """
    import numpy as np
    import warp as wp

    from asmwarp.assembly import load_assembly
    from asmwarp.sequence import plan_assembly

    wp.config.log_level = wp.LOG_ERROR  # a worker's module-load lines would drown the progress bar
    t0 = time.perf_counter()
    try:
        assembly = load_assembly(task.item.path, allow_open=task.allow_open)
        config, seq = plan_configs(task, len(assembly.parts) == 2)
        plan = plan_assembly(assembly, planner=task.planner, seq_planner=task.seq_planner, rotation=task.rotation,
                             config=config, seq=seq, rng=np.random.default_rng(task.seed), seed=task.seed,
                             device=task.device, assemble=False)
        return record_plan(task, plan, assembly, t0)
    except Exception as exc:  # recorded, and the run goes on (see the module docstring)
        record = error_record(task, f"{type(exc).__name__}: {exc}", traceback.format_exc(),
                              wall_s=time.perf_counter() - t0)
    write_record(task, record)
    return record


def record_plan(task: Task, plan: dict, assembly, started: float) -> dict:
    """Write a task's plan, re-check it with the independent checker against ``assembly``, and
    write (and return) its record; ``started``: the ``time.perf_counter()`` at which the task
    began (for its wall time).

    A claimed success is checked whole, however long that takes. The partial path of any other
    outcome is checked within the task's own budget (``max_time``): it only says whether what
    the planner did was clean, and a long screw's partial path would otherwise hold its worker
    for longer than the search. Past that, its ``valid`` is None (not checked)."""
    from asmwarp.check import check_plan
    from asmwarp.check_walk import CheckDeadline
    from asmwarp.io import atomic_write_json

    atomic_write_json(task.plan_path, plan)
    success = plan["status"] in PLAN_OK_STATUSES
    t0 = time.perf_counter()
    try:
        report = check_plan(plan, assembly, deadline=None if success else t0 + task.max_time)
        valid, check_s, problems = report.valid, report.time_s, report.problems[:5]
    except CheckDeadline as exc:
        valid, check_s = None, time.perf_counter() - t0
        problems = [f"the partial path was not checked within the task's budget ({task.max_time:g} s): {exc}"]
    removed = sum(len(s["parts"]) for s in plan["disassembly"] if s["status"] in OK_STATUSES)
    record = task_record(
        task, status=plan["status"], valid=valid, success=success and bool(valid), removed=removed,
        time_s=plan["time_s"], check_s=check_s, wall_s=time.perf_counter() - started, check_problems=problems,
        error=None,
    )
    write_record(task, record)
    return record


def error_record(task: Task, error: str, trace: str = "", *, wall_s: float = 0.0) -> dict:
    """The record of a task that raised or whose worker died."""
    return task_record(task, status=Status.ERROR, valid=False, success=False, removed=0, time_s=wall_s, check_s=0.0,
                   wall_s=wall_s, check_problems=[], error=error, traceback=trace)


def write_record(task: Task, record: dict) -> None:
    """Write a task's record (atomically) where its task says."""
    from asmwarp.io import atomic_write_json

    atomic_write_json(task.result_path, record)


def task_setting(task: Task, key: str):
    """A task's setting as its JSON record holds it (a tuple as a list)."""
    value = getattr(task, key)
    return list(value) if isinstance(value, tuple) else value



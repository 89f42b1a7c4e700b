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
when the device is CUDA; ``batched`` (``asmwarp.batched``, the default on a GPU) streams every
two-part search through one shared batch of worlds on the device, with loading, checking and
writing in worker processes beside it.
"""

from __future__ import annotations

import multiprocessing
import os
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Sequence

from asmwarp.config import (
    BenchConfig,
    GridPrecision,
    PlanConfig,
    SequenceConfig,
    SequencePlanner,
)
from asmwarp.config import cpu_threads as resolve_threads
from asmwarp.io import TEMP_SUFFIX
from asmwarp.overrides import apply_overrides
from asmwarp.status import Status
from asmwarp.tasks import (
    RESUME_SETTINGS,
    Item,
    Task,
    error_record,
    read_result,
    run_name,
    run_task,
    task_setting,
    write_record,
)
from asmwarp.workers import die_with_parent

EXECUTORS = ("auto", "local", "batched", "ray")
"""``run_bench``'s executors: local processes, the batched device executor (``asmwarp.batched``),
Ray, or auto (batched on a GPU, else local)."""
ROTATION_CATEGORIES = {"screw": "screw", "puzzle": "puzzle", "others": "others", "general": "others"}
"""A truth category -> the paper's rotational category (Table 2); ../shared/data says 'general'
for the paper's 'others'."""
NOT_PART_FORMATS = frozenset({"zip", "bz2", "tar.gz", "tar.bz2", "xyz", "dxf"})
"""trimesh formats that are archives, point clouds or drawings, never a part's solid."""
TWO_PART, ROTATIONAL, MULTI_PART = "two-part", "rotational", "multi-part"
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
    stages: dict = field(default_factory=dict)
    """The batched executor's device process: seconds in each stage (``asmwarp.batched.STAGES``);
    empty for the other executors."""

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
                write_record(task, record)
                records.append(record)
                progress.started()
                progress.finished(record)
            continue
        lost, queue = _pool_run(queue, workers, progress, records)
        suspects.extend(lost)
    return records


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
                write_record(task, record)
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
    if executor not in EXECUTORS:
        raise InputError(f"--executor {executor}", f"must be one of {', '.join(EXECUTORS)}")
    if grid_precision not in GridPrecision.values():
        raise InputError(f"--grid-precision {grid_precision}", f"is not a grid precision (have: {', '.join(GridPrecision.values())})")
    try:
        apply_overrides(overrides, PlanConfig(), SequenceConfig())
    except ValueError as exc:
        raise InputError("--set", str(exc)) from None


def _executor(executor: str, device: str, workers: int | None, threads: int | None,
              config: BenchConfig) -> tuple[str, int, int]:
    """The executor, the worker count and each task's CPU threads a run uses: 'auto' is batched
    on a GPU, else local; no count is 1 for local, ``BenchConfig.batched_workers_per_core`` per
    core for batched; no thread count shares the cores out (W local workers get cores // W
    each, a Ray task its one CPU, the batched executor's device process, which steps every
    search, all of them)."""
    if executor == "auto":
        executor = "batched" if device.startswith("cuda") else "local"
    if workers is None:
        workers = max(1, round(resolve_threads(0) * config.batched_workers_per_core)) if executor == "batched" else 1
    if threads is None:
        threads = 1 if executor == "ray" else 0 if executor == "batched" else max(1, resolve_threads(0) // max(1, workers))
    return executor, workers, threads


def run_bench(dataset: str | os.PathLike, log_dir: str | os.PathLike, *, planner: str = "bfs",
              seq_planner: str = SequencePlanner.PROG_QUEUE, rotation: bool = False, seeds: list[int] = (0,),
              max_time: float | None = None, device: str = "cpu",
              workers: int | None = None, executor: str = "auto", ray_address: str | None = None,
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
        workers: local processes at once; for ``batched``, its worker processes beside the
            device. Default: 1 for ``local``, ``BenchConfig.batched_workers_per_core`` per core
            for ``batched``.
        executor: 'local', 'ray', 'batched' (``asmwarp.batched``: every two-part search in one
            shared batch on the device), or 'auto': batched on a GPU, else local.
        ray_address: a Ray cluster's address; default a local Ray instance.
        progress: show the progress bar.
        allow_open: accept meshes that are not watertight.
        config: budgets per kind (the paper's by default), size classes, Ray resources.
        cpu_threads: host threads of each CPU plan (``SimConfig.cpu_threads``); None shares the
            cores out: ``workers`` local processes get cores // workers each, a Ray task 1.
        grid_precision: storage of every plan's SDF grids (``SimConfig.grid_precision``).
        redo_errors: run the tasks whose record is an error again, replacing those records.
        overrides: ``SECTION.FIELD=VALUE`` changes to every planner's configuration
            (``asmwarp.overrides.apply_overrides``); the check after each plan keeps the defaults.

    Raises:
        InputError: a bad planner, executor, precision or override, or a log folder holding results made
            with other ``RESUME_SETTINGS`` (nothing is run or written then; with ``redo_errors``
            an error record, which is replaced anyway, is not held to them). The thread count is
            not one of them: it changes a plan's time, never the plan.

    Returns:
        A BenchSummary. Results are in the log folder; ``asmwarp.report`` tabulates them.
    """
    _refuse_bad_settings(planner, seq_planner, executor, grid_precision, overrides)
    executor, workers, threads = _executor(executor, device, workers, cpu_threads, config)
    t0 = time.perf_counter()
    log = Path(log_dir)
    items = discover(dataset)
    tasks = make_tasks(items, log, planner=planner, seq_planner=seq_planner, rotation=rotation, seeds=list(seeds),
                       max_time=max_time, path_time=config.path_time, device=device, allow_open=allow_open,
                       config=config)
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
    stages: dict = {}
    try:
        if executor == "ray":
            new = _run_ray(todo, bar, address=ray_address, config=config) if todo else []
        elif executor == "batched":
            from asmwarp.batched import run_batched  # loads Warp, which the other executors' parent never needs

            new, stages = run_batched(todo, workers, bar, config) if todo else ([], {})
        else:
            new = _run_local(todo, max(1, workers), bar) if todo else []
    finally:
        bar.close()
    every = done + new
    return BenchSummary(total=len(tasks), skipped=len(done), ran=len(new), succeeded=sum(r["success"] for r in every),
                        errors=sum(r["status"] == Status.ERROR for r in every), time_s=time.perf_counter() - t0,
                        stages=stages)


def settings_differ(task: Task, record: dict) -> list[str]:
    """The ``RESUME_SETTINGS`` in which a result record differs from its task, as 'name: record vs run'.

    A setting the record lacks (one written by an older version, and not in ``RESUME_DEFAULTS``,
    which ``read_result`` fills in) counts as matching.
    """
    return [f"{key}: {record[key]} in the log vs {task_setting(task, key)} now" for key in RESUME_SETTINGS
            if record.get(key, task_setting(task, key)) != task_setting(task, key)]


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

"""``asmwarp bench``'s batched executor: the BFS path searches of a dataset's two-part assemblies
(rotational ones included) streamed through one shared batch of worlds on one device
(``asmwarp.bfs.BfsBatch``), with the host work beside it in worker processes.

Each task has a *lane*, one worker process (task i: lane i mod workers), which
  1. loads its assembly and prepares its scene on the host (``simulation.prepare_scene``), up to
     ``BenchConfig.batched_prepared`` assemblies ahead of the device;
  2. runs the strict check of each of its candidate paths (``disassembly.StrictGate`` with
     ``elsewhere``) while the batch steps the other searches on;
  3. writes its plan, re-checks it with the independent checker and writes its record
     (``tasks.record_plan``), while the device plans the next assemblies.
One lane per task keeps an assembly's meshes and check geometry in one process. This process
finishes each scene on the device (SDF grids from the shared cache, built on the device on a
miss), adds its search to the batch as soon as it is ready, at most
``BenchConfig.batched_searches`` at once, and writes nothing itself.

Each search holds as many worlds as it would alone (``BfsBatch``), so its plan is the one
``asmwarp plan`` makes alone: bit for bit on the CPU. On a GPU several device processes
(``BenchConfig.batched_shards``) each stream a share of the tasks with a share of the lanes. A
task the batch does not take (another planner, or three parts or more: a sequence) runs whole
in a lane (``tasks.run_task``) after the batched ones, as many at once as there were device
processes (each opens a CUDA context of its own). A task that fails is recorded with its error
and the run goes on; a lane that dies is replaced, and the tasks it held are recorded as errors.
"""

from __future__ import annotations

import multiprocessing
import os
import queue
import time
import traceback
from collections import OrderedDict, deque
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, as_completed, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from functools import partial

from asmwarp.actions import action_set
from asmwarp.bfs import BfsBatch, BfsSearch, PlannerBfs
from asmwarp.config import BenchConfig, PlanConfig
from asmwarp.disassembly import StrictGate, check_verdict, removal_plan, two_part_moving
from asmwarp.search import Budget, RemovalProblem, seconds_until
from asmwarp.simulation import Scene, default_worlds, prepare_scene
from asmwarp.tasks import Task, error_record, plan_configs, record_plan, run_task, write_record
from asmwarp.workers import die_with_parent

STAGES = ("join", "scene", "step", "simulate", "end", "wait")
"""Where the device process's time goes: joining searches (of it, finishing scenes on the device),
stepping the batches (of it, simulating: loading the worlds, the launch and reading back; the
rest is the search's host work), ending searches (their steps and plans), and waiting for the
lanes (the rest of the loop: collecting records, waiting for a prepared assembly, a verdict or a
record)."""
GPU_SHARDS = 4
"""Device processes sharing one GPU when ``BenchConfig.batched_shards`` is None [-]: one cannot
keep up with its searches' host work, and with two or four the workers are the limit
(benchmarks/RESULTS.md)."""
SHARD_POLL_S = 1.0
"""How often the run's process looks whether its device processes are still alive [s]."""
LANE_ASSEMBLIES = 8
"""Assemblies a lane keeps loaded, with their check geometry, most recently used [-]: those it
is preparing, checking and finishing at once."""


def batched(task: Task) -> bool:
    """Whether the batched executor plans ``task`` in its shared batch: a BFS path search of a
    two-part assembly."""
    return task.planner == PlannerBfs.name and task.item.parts == 2


# --------------------------------------------------------------------------------------------
# what a lane runs

_LOADED: OrderedDict = OrderedDict()
"""A lane's loaded assemblies: (folder, allow_open) -> (Assembly, StepVerifier)."""


def _lane_assembly(task: Task):
    """The task's assembly and its strict checker in this lane, loaded once."""
    from asmwarp.assembly import load_assembly
    from asmwarp.check import StepVerifier

    key = (task.item.path, task.allow_open)
    if key not in _LOADED:
        assembly = load_assembly(task.item.path, allow_open=task.allow_open)
        _LOADED[key] = (assembly, StepVerifier(assembly))
    _LOADED.move_to_end(key)
    while len(_LOADED) > LANE_ASSEMBLIES:
        _LOADED.popitem(last=False)
    return _LOADED[key]


def lane_prepare(task: Task):
    """Load a task's assembly and prepare its scene on the host (``ScenePrep``)."""
    import warp as wp

    wp.config.log_level = wp.LOG_ERROR
    assembly, _ = _lane_assembly(task)
    config, _ = plan_configs(task, two_part=True)
    return prepare_scene(assembly, config.sim)


def lane_verdict(task: Task, step: dict, present: list[str], left: float | None) -> tuple[bool | None, int | None]:
    """The strict check of a candidate step of the task (``disassembly.check_verdict``), within
    ``left`` seconds (None: no limit)."""
    _, verifier = _lane_assembly(task)
    return check_verdict(verifier, step, present, None if left is None else time.perf_counter() + left)


def lane_finish(task: Task, plan: dict, elapsed: float) -> dict:
    """Hold a planned task's plan to the whole-plan check (``sequence.checked_plan``), write it,
    re-check it and write its record (``tasks.record_plan``); ``elapsed``: the task's seconds
    so far."""
    from asmwarp.sequence import checked_plan

    started = time.perf_counter() - elapsed
    try:
        assembly, _ = _lane_assembly(task)
        return record_plan(task, checked_plan(plan, assembly), assembly, started)
    except Exception as exc:  # recorded, and the run goes on
        record = error_record(task, f"{type(exc).__name__}: {exc}", traceback.format_exc(),
                              wall_s=time.perf_counter() - started)
        write_record(task, record)
        return record


# --------------------------------------------------------------------------------------------
# the device process


@dataclass
class _Job:
    """A batched task on its way through the device process."""

    task: Task
    lane: int
    started: float
    """``time.perf_counter()`` when its preparation was submitted."""
    config: PlanConfig | None = None
    scene: Scene | None = None
    gate: StrictGate | None = None
    problem: RemovalProblem | None = None
    search: BfsSearch | None = None


class Lanes:
    """``count`` worker processes, each a pool of one (``die_with_parent``); a lane that dies is
    replaced by a fresh one on its next task."""

    def __init__(self, count: int):
        self.pools: list[ProcessPoolExecutor | None] = [None] * max(1, int(count))

    def __len__(self) -> int:
        return len(self.pools)

    def submit(self, lane: int, fn, *args) -> Future:
        """``fn(*args)`` in lane ``lane``, started afresh when it has none or its process died."""
        if self.pools[lane] is not None:
            try:
                return self.pools[lane].submit(fn, *args)
            except BrokenProcessPool:  # its process died: what it held is already failed
                self.pools[lane].shutdown(wait=False)
        self.pools[lane] = ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("spawn"),
                                               initializer=die_with_parent, initargs=(os.getpid(),))
        return self.pools[lane].submit(fn, *args)

    def shutdown(self) -> None:
        for pool in self.pools:
            if pool is not None:
                pool.shutdown(wait=True, cancel_futures=True)


class Stream:
    """The batched tasks streamed through the device: prepared in their lanes, searched in the
    shared batches (one per rotation mode and world cap), finished in their lanes."""

    def __init__(self, tasks: list[Task], lanes: Lanes, progress, config: BenchConfig):
        self.lanes, self.progress, self.config = lanes, progress, config
        self.todo = deque(tasks)
        self.count = 0
        self.preparing: deque[tuple[_Job, Future]] = deque()
        self.searching: dict[int, _Job] = {}
        """id(search) -> its job."""
        self.finishing: dict[Future, _Job] = {}
        self.batches: dict[tuple[bool, int], BfsBatch] = {}
        self.records: list[dict] = []
        self.seconds = dict.fromkeys(STAGES, 0.0)
        """Seconds this process spent in each of ``STAGES``."""

    def run(self) -> list[dict]:
        while self.todo or self.preparing or self.searching or self.finishing:
            self._prepare()
            t0 = time.perf_counter()
            self._join()
            t1 = time.perf_counter()
            stepped, ended = self._step()
            t2 = time.perf_counter()
            for job in ended:
                self._end(job)
            t3 = time.perf_counter()
            self._collect()
            if not stepped:
                self._wait()
            for stage, seconds in (("join", t1 - t0), ("step", t2 - t1), ("end", t3 - t2),
                                   ("wait", time.perf_counter() - t3)):
                self.seconds[stage] += seconds
        self.seconds["simulate"] = sum(b.sim_s for b in self.batches.values())
        return self.records

    def _prepare(self) -> None:
        ahead = self.config.batched_prepared * len(self.lanes)
        while self.todo and len(self.preparing) < ahead:
            task = self.todo.popleft()
            job = _Job(task, self.count % len(self.lanes), time.perf_counter())
            self.count += 1
            self.preparing.append((job, self.lanes.submit(job.lane, lane_prepare, task)))
            self.progress.started()

    def _join(self) -> None:
        """Add the prepared assemblies' searches to their batches, in submission order: at once
        when no search is live, else ``BenchConfig.batched_join`` at a time (each join merges the
        batch's models again), or the last ones."""
        ready = next((k for k, (_, f) in enumerate(self.preparing) if not f.done()), len(self.preparing))
        if self.searching and ready < min(self.config.batched_join, len(self.preparing)):
            return
        while self.preparing and self.preparing[0][1].done() and len(self.searching) < self.config.batched_searches:
            job, future = self.preparing.popleft()
            try:
                self._start(job, future.result())
            except Exception as exc:  # a bad input or a dead lane: this task's record, and on
                self._fail(job, exc)

    def _start(self, job: _Job, prep) -> None:
        task = job.task
        job.config = config = plan_configs(task, two_part=True)[0]
        t0 = time.perf_counter()
        job.scene = Scene.finish(prep, sdf=config.sdf, device=task.device)
        self.seconds["scene"] += time.perf_counter() - t0
        job.gate = gate = StrictGate(job.scene, elsewhere=partial(self._check, job))
        job.problem = gate.removal(two_part_moving(job.scene), (), config.search, rotation=task.rotation)
        slots = default_worlds(task.device, len(action_set(config.search, rotation=task.rotation)))
        key = (task.rotation, slots)
        if key not in self.batches:
            self.batches[key] = BfsBatch(slots * self.config.batched_searches, rotation=task.rotation, slots=slots,
                                         max_depth=config.search.max_depth)
        budget = Budget(seconds=config.search.max_time, expansions=config.search.max_expansions)
        job.search = self.batches[key].add(job.problem, budget)
        self.searching[id(job.search)] = job

    def _check(self, job: _Job, step: dict, present: list[str], left: float | None) -> Future:
        return self.lanes.submit(job.lane, lane_verdict, job.task, step, present, left)

    def _step(self) -> tuple[bool, list[_Job]]:
        """One planning step of every batch with searches: whether any launched, and the jobs
        whose searches ended."""
        stepped, ended = False, []
        for batch in self.batches.values():
            if not batch.live:
                continue
            before = batch.launches
            ended += [self.searching.pop(id(search)) for search in batch.step(block=False)]
            stepped |= batch.launches > before
        return stepped, ended

    def _end(self, job: _Job) -> None:
        """An ended search's plan, sent to its lane to be checked and written."""
        task, result = job.task, job.search.result
        if job.search.error is not None:
            self._fail(job, RuntimeError(job.search.error))
            return
        step = job.gate.result(job.problem, result)
        step.time_s = result.time_s
        plan = removal_plan(job.scene.assembly, [step], planner=task.planner, config=job.config, seed=task.seed,
                            device=job.scene.device, time_s=result.time_s, scene=job.scene)
        self.finishing[self.lanes.submit(job.lane, lane_finish, task, plan, time.perf_counter() - job.started)] = job

    def _collect(self) -> None:
        for future in [f for f in self.finishing if f.done()]:
            job = self.finishing.pop(future)
            try:
                record = future.result()
            except Exception as exc:  # the lane died while it finished the task
                self._fail(job, exc)
                continue
            self.records.append(record)
            self.progress.finished(record)

    def _fail(self, job: _Job, exc: BaseException) -> None:
        reason = "the worker process died" if isinstance(exc, BrokenProcessPool) else f"{type(exc).__name__}: {exc}"
        record = error_record(job.task, reason, "".join(traceback.format_exception(exc)),
                              wall_s=time.perf_counter() - job.started)
        write_record(job.task, record)
        self.records.append(record)
        self.progress.finished(record)

    def _wait(self) -> None:
        """Nothing launched: wait for the next thing any step waits on (a prepared assembly, a
        verdict, a finished record), at most until the nearest search deadline."""
        unready = [f for _, f in self.preparing if not f.done()][:1]
        futures = (unready if len(self.searching) < self.config.batched_searches else []) + list(self.finishing)
        deadlines = []
        for batch in self.batches.values():
            futures += batch.verdicts()
            deadlines += [d] if (d := batch.next_deadline()) is not None else []
        if futures:
            wait(futures, timeout=seconds_until(min(deadlines, default=None)), return_when=FIRST_COMPLETED)


class _Relay:
    """A shard's progress, sent to the run's process: ('started', n) and ('finished', record)."""

    def __init__(self, messages):
        self.messages = messages

    def started(self, n: int = 1) -> None:
        self.messages.put(("started", n))

    def finished(self, record: dict) -> None:
        self.messages.put(("finished", record))


def shard_main(parent_pid: int, tasks: list[Task], workers: int, config: BenchConfig, messages) -> None:
    """One device process of a sharded run (``BenchConfig.batched_shards``): its tasks streamed
    through its own batch with ``workers`` lanes, every record and finally ('done', seconds per
    stage) sent on ``messages``. It ends with the run's process (``die_with_parent``)."""
    import warp as wp

    die_with_parent(parent_pid)
    wp.config.log_level = wp.LOG_ERROR
    lanes = Lanes(workers)
    try:
        stream = Stream(tasks, lanes, _Relay(messages), config)
        stream.run()
    finally:
        lanes.shutdown()
    messages.put(("done", stream.seconds))


def _sharded(tasks: list[Task], workers: int, progress, config: BenchConfig, shards: int) -> tuple[list[dict], dict]:
    """``tasks`` dealt round-robin to ``shards`` device processes (``shard_main``), each with its
    share of the ``workers`` lanes; their records, and their seconds per stage summed. The tasks of
    a device process that died without a record are recorded as errors."""
    ctx = multiprocessing.get_context("spawn")
    messages = ctx.Queue()
    deals = [tasks[k::shards] for k in range(shards)]
    procs = [ctx.Process(target=shard_main, args=(os.getpid(), deal, max(1, workers // shards), config, messages),
                         name=f"asmwarp-shard-{k}") for k, deal in enumerate(deals) if deal]
    for proc in procs:
        proc.start()
    records, seconds, done, started = [], dict.fromkeys(STAGES, 0.0), 0, 0
    while done < len(procs):
        try:
            kind, body = messages.get(timeout=SHARD_POLL_S)
        except queue.Empty:
            if all(not p.is_alive() for p in procs):
                break  # one died without its 'done': its unrecorded tasks are errors below
            continue
        if kind == "started":
            started += body
            progress.started(body)
        elif kind == "finished":
            records.append(body)
            progress.finished(body)
        else:
            done += 1
            for stage, value in body.items():
                seconds[stage] += value
    for proc in procs:
        proc.join()
    have = {(r["assembly"], r["seed"]) for r in records}
    running = started - len(records)  # started in a device process that died: shown as running
    for task in tasks:
        if (task.item.id, task.seed) not in have:
            record = error_record(task, "the device process died while planning this assembly")
            write_record(task, record)
            records.append(record)
            if running:
                running -= 1
            else:
                progress.started()
            progress.finished(record)
    return records, seconds


def run_batched(todo: list[Task], workers: int, progress,
                config: BenchConfig = BenchConfig()) -> tuple[list[dict], dict[str, float]]:
    """Run ``todo`` with the batched executor (see the module docstring) on ``workers`` lanes,
    in ``BenchConfig.batched_shards`` device processes. Returns their records (each also written beside its plan) and the
    seconds the device processes spent in each of ``STAGES``."""
    mine = [t for t in todo if batched(t)]
    shards = config.batched_shards
    if shards is None:
        shards = GPU_SHARDS if mine and mine[0].device.startswith("cuda") else 1
    lanes = Lanes(workers)
    try:
        if shards > 1:
            records, seconds = _sharded(mine, workers, progress, config, shards)
        else:
            stream = Stream(mine, lanes, progress, config)
            records, seconds = stream.run(), stream.seconds
        # at most as many at once as there were device processes: each opens its own CUDA context
        width = max(1, min(len(lanes), shards))
        whole = {lanes.submit(k % width, run_task, t): t for k, t in enumerate(t for t in todo if not batched(t))}
        progress.started(len(whole))
        for future in as_completed(whole):
            task = whole[future]
            try:
                record = future.result()
            except BrokenProcessPool:
                record = error_record(task, "the worker process died while planning this assembly")
                write_record(task, record)
            records.append(record)
            progress.finished(record)
    finally:
        lanes.shutdown()
    return records, seconds

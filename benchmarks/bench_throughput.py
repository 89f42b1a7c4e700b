"""Plan time and throughput over a dataset: ``asmwarp bench`` run end to end on several devices
and worker counts over the same assemblies, same seeds, every plan checked.

Usage:
    python benchmarks/bench_throughput.py --dataset DIR [--configs cuda:1,cuda:4,cpu:1] [--out F]
    python benchmarks/bench_throughput.py --generate 100 --seed 0 --work /tmp/tp   # generates first

A config ``DEVICE:WORKERS`` runs every assembly with ``WORKERS`` processes at once on ``DEVICE``
(several plans share one GPU that way); ``cpu:WORKERSxTHREADS`` fixes each CPU plan's host threads
(``SimConfig.cpu_threads``; default the cores shared out over the workers), so ``cpu:1x1,cpu:1x16``
compares one plan at a time on one core and on sixteen; a suffix ``@float16`` plans on
half-precision grids (``SimConfig.grid_precision``), so ``cpu:2,cpu:2@float16`` compares the
grids' storage; ``/batched`` runs ``asmwarp bench --executor batched`` (every two-part search in
one shared batch on the device, with WORKERS worker processes beside it; ``/batchedN``: in N
device processes, ``BenchConfig.batched_shards``; default ``/local``, one plan per process), and
``!cold`` gives the run an empty SDF cache of its own, so that it builds every grid itself:
``cpu:16,cuda:15/batched,cuda:15/batched!cold``. Every config gets its own log folder, so each plans
everything from scratch. SDF grids come from the shared cache, filled by a priming pass over the
dataset (on a GPU when a config uses one) before any timing (``--no-prime`` to skip), and Warp's
kernels are compiled by a one-item warm-up run per device, so no config pays for either
(``--prime-device cuda`` primes a CPU-only run on the GPU).

Validation before a config is reported: it planned every assembly, no task raised,
and every plan that claims success passed ``asmwarp check`` (``bench`` counts a plan that fails
the check as a failure; here it fails the benchmark: VALIDATION FAILED, exit 2).

Output lines (``name.metric value``), per config ``<device>_w<workers>`` (``_t<threads>`` when given):
    wall_s, assemblies_per_min, succeeded, plan_s_median / _mean / _p90 (the plan's own time,
    ``time_s`` of the record: search plus scene set-up), task_s_median (plan + check + loading),
and, against the first config, ``plan_ratio_median`` (median over assemblies of first / this
plan time), ``throughput_ratio`` and ``success_differs`` (assemblies that succeeded in one of the
two runs only).
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import NamedTuple
from unittest import mock

import numpy as np

from asmwarp.bench import discover, read_results, run_bench
from asmwarp.config import BenchConfig, GridPrecision
from asmwarp.sdf import CACHE_ENV
from asmwarp.status import PLAN_OK_STATUSES

from report import emit, machine_meta, write_doc

P90 = 90
"""Percentile reported beside the median and the mean [%]."""


class Config(NamedTuple):
    """One run over the dataset."""

    device: str
    workers: int
    threads: int | None
    precision: str
    executor: str = "local"
    """``asmwarp bench``'s executor: local processes, or batched (one shared batch on the device)."""
    cold: bool = False
    """Run with an empty SDF cache of its own (every grid built inside the run)."""
    shards: int | None = None
    """The batched executor's device processes (``BenchConfig.batched_shards``; None: its default)."""


def parse_configs(text: str) -> list[Config]:
    """``DEVICE:WORKERS[xTHREADS][@PRECISION][/EXECUTOR][!cold],...`` -> ``Config`` each (precision
    default float32, executor default local)."""
    out = []
    for item in text.split(","):
        item, _, cold = item.strip().partition("!")
        item, _, executor = item.partition("/")
        item, _, precision = item.partition("@")
        device, _, spec = item.partition(":")
        workers, _, threads = spec.partition("x")
        shards = executor.removeprefix("batched") if executor.startswith("batched") else ""
        out.append(Config(device, int(workers or 1), int(threads) if threads else None,
                          precision or GridPrecision.FLOAT32, executor.rstrip("0123456789") or "local", cold == "cold",
                          int(shards) if shards else None))
    return out


def config_name(config: Config) -> str:
    return (f"{config.device.replace(':', '')}_w{config.workers}" + ("" if config.threads is None else f"_t{config.threads}")
            + ("" if config.precision == GridPrecision.FLOAT32 else f"_{config.precision}")
            + ("" if config.executor == "local" else f"_{config.executor}{config.shards or ''}")
            + ("_cold" if config.cold else ""))


def prime(dataset: Path, device: str, allow_open: bool = False) -> float:
    """Build every assembly's SDF grids into the cache (the cache key does not depend on the
    device that built a grid); seconds taken."""
    from asmwarp.assembly import load_assembly
    from asmwarp.simulation import Scene

    t0 = time.perf_counter()
    for item in discover(dataset):
        Scene.build(load_assembly(item.path, allow_open=allow_open), device=device)
    return time.perf_counter() - t0


def warm_up(dataset: Path, device: str, precision: str, work: Path, max_time: float, allow_open: bool = False) -> None:
    """Plan the first assembly once on the device with grids of ``precision``, so the kernels of
    that variant are compiled and cached."""
    first = Path(discover(dataset)[0].path)
    one = work / "warmup_data"
    shutil.rmtree(one, ignore_errors=True)
    one.mkdir(parents=True)
    (one / first.name).symlink_to(first.resolve())
    run_bench(one, work / f"warmup_{device.replace(':', '_')}_{precision}", device=device, max_time=max_time, progress=False,
              grid_precision=precision, allow_open=allow_open)


def run_config(dataset: Path, work: Path, config: Config, max_time: float, allow_open: bool = False) -> dict:
    name = config_name(config)
    log = work / f"logs_{name}"
    shutil.rmtree(log, ignore_errors=True)
    cache = {}
    if config.cold:  # an empty cache of its own: the run (and its spawned workers) builds every grid
        cache = {CACHE_ENV: str(work / f"sdf_cache_{name}")}
        shutil.rmtree(cache[CACHE_ENV], ignore_errors=True)
    with mock.patch.dict(os.environ, cache):
        summary = run_bench(dataset, log, device=config.device, workers=config.workers, max_time=max_time,
                            progress=False, config=BenchConfig(batched_shards=config.shards), cpu_threads=config.threads,
                            grid_precision=config.precision, executor=config.executor, allow_open=allow_open)
    records = read_results(log)
    return {"name": name, "device": config.device, "workers": config.workers, "threads": config.threads,
            "executor": config.executor, "cold": config.cold, "wall_s": summary.time_s, "records": records,
            "stages": summary.stages}


def validate(runs: list[dict], count: int) -> list[str]:
    problems = []
    for run in runs:
        name = run["name"]
        recs = run["records"]
        if len(recs) != count:
            problems.append(f"{name}: {len(recs)} records for {count} assemblies")
        for r in recs:
            if r["status"] == "error":
                problems.append(f"{name}: {r['assembly']} raised: {r['error']}")
            elif r["status"] in PLAN_OK_STATUSES and not r["valid"]:
                problems.append(f"{name}: {r['assembly']} claims success but fails the check: {r['check_problems']}")
    return problems


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dataset", type=Path, help="folder of assemblies (see asmwarp bench)")
    ap.add_argument("--generate", type=int, default=0, help="generate this many two-part assemblies first")
    ap.add_argument("--seed", type=int, default=0, help="seed of --generate")
    ap.add_argument("--configs", default="cpu:1", help="DEVICE:WORKERS[xTHREADS][@PRECISION],... (default cpu:1)")
    ap.add_argument("--max-time", type=float, default=BenchConfig().two_part_time, help="budget per assembly [s]")
    ap.add_argument("--work", type=Path, default=None, help="folder for logs (default: a temporary one)")
    ap.add_argument("--no-prime", action="store_true", help="do not fill the SDF cache before timing")
    ap.add_argument("--allow-open", action="store_true", help="accept meshes that are not watertight (real data)")
    ap.add_argument("--prime-device", default=None,
                    help="device that fills the SDF cache (default: the first config's GPU, else the CPU)")
    ap.add_argument("--out", type=Path, default=Path("bench_out/bench_throughput.json"))
    args = ap.parse_args()
    work = args.work or Path(tempfile.mkdtemp(prefix="asmwarp_tp_"))
    work.mkdir(parents=True, exist_ok=True)
    dataset = args.dataset
    if args.generate:
        from asmwarp.dataset import generate_dataset

        dataset = work / "dataset"
        if not (dataset / "two-part").is_dir():
            generate_dataset(dataset, kind="two-part", count=args.generate, seed=args.seed)
    if dataset is None:
        ap.error("give --dataset or --generate")
    count = len(discover(dataset))
    configs = parse_configs(args.configs)
    results: dict = {}
    if not args.no_prime:
        # grids build fastest on a GPU; the cache serves every device alike
        gpus = [c.device for c in configs if c.device.startswith("cuda")]
        emit(results, "prime.sdf_s", prime(dataset, args.prime_device or (gpus[0] if gpus else "cpu"), args.allow_open))
    for device, precision in dict.fromkeys((c.device, c.precision) for c in configs):
        warm_up(dataset, device, precision, work, args.max_time, args.allow_open)
    emit(results, "dataset.assemblies", count)
    runs: list[dict] = []
    base = None
    for config in configs:  # each config is validated, reported and saved as it ends
        run = run_config(dataset, work, config, args.max_time, args.allow_open)
        problems = validate([run], count)
        if problems:
            for p in problems:
                print(f"VALIDATION FAILED: {p}")
            return 2
        runs.append(run)
        name = run["name"]
        plan = {r["assembly"]: r["time_s"] for r in run["records"]}
        times = np.array(list(plan.values()))
        emit(results, f"{name}.wall_s", run["wall_s"])
        emit(results, f"{name}.assemblies_per_min", 60.0 * count / run["wall_s"])
        emit(results, f"{name}.succeeded", sum(r["success"] for r in run["records"]))
        emit(results, f"{name}.plan_s_median", float(np.median(times)))
        emit(results, f"{name}.plan_s_mean", float(np.mean(times)))
        emit(results, f"{name}.plan_s_p{P90}", float(np.percentile(times, P90)))
        emit(results, f"{name}.task_s_median", float(np.median([r["wall_s"] for r in run["records"]])))
        for stage, seconds in run["stages"].items():  # the batched executor's device process
            emit(results, f"{name}.device_process.{stage}_s", seconds)
        won = {r["assembly"] for r in run["records"] if r["success"]}
        if base is None:
            base = (plan, run["wall_s"], won)
        else:
            both = [a for a in plan if a in base[0]]
            emit(results, f"{name}.plan_ratio_median", float(np.median([base[0][a] / plan[a] for a in both])))
            emit(results, f"{name}.throughput_ratio", base[1] / run["wall_s"])
            emit(results, f"{name}.success_differs", len(won ^ base[2]))
        plans = {r["name"]: {x["assembly"]: x["time_s"] for x in r["records"]} for r in runs}
        doc = {"benchmark": "bench_throughput", "meta": machine_meta(configs[0].device),
               "args": {k: str(v) for k, v in vars(args).items()}, "results": results, "plan_s": plans,
               "partial": len(runs) < len(configs)}
        write_doc(args.out, doc)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

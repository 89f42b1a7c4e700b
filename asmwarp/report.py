"""Benchmark tables and plots in the paper's layout from a log folder of ``asmwarp bench``.

* Table 2: two-part success % (two-part overall; rotational screw, puzzle, others, overall).
* Table 3: multi-part success % by size class (small 3-9, medium 10-49, large 50+, overall).
* Table 4: mean time per removed part [s] of the successful multi-part runs, by size class.

A run counts as a success only when its plan succeeded *and* passed the independent checker
(``asmwarp check``), which ``asmwarp bench`` ran on it. Percentages average over every assembly
and seed of a cell (the paper averages over seeds the same way). Cells with no run are '-'.
Plots: success against time budget (the fraction of runs that succeeded within t seconds), and
a histogram of time per removed part, one series per planner.
"""

from __future__ import annotations

import csv
import io
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from asmwarp.bench import MULTI_PART, ROTATIONAL, TWO_PART, read_results, run_name, size_class
from asmwarp.config import BenchConfig
from asmwarp.io import atomic_write_bytes
from asmwarp.status import PLAN_OK_STATUSES

METHOD_NAMES = {
    "rrt": "RRT", "rrt-connect": "RRT-Connect", "birrt": "BiRRT", "trrt": "T-RRT", "matevec-trrt": "MV+T-RRT",
    "bk-rrt": "BK-RRT",
}
"""The paper's row names of the baselines; BFS rows read 'Ours' (see ``method_name``)."""
ROTATION_COLUMNS = ("screw", "puzzle", "others")
SIZE_CLASSES = ("small", "medium", "large")
EMPTY = "-"


def method_name(record: dict) -> str:
    """The paper's row name of a record's planner configuration."""
    if record["planner"] == "bfs":
        name = "Ours"
        if record["parts"] > 2:
            name += " (Prog. BFS)" if record["seq_planner"] == "prog-queue" else f" (Full BFS, {record['seq_planner']})"
    else:
        name = METHOD_NAMES.get(record["planner"], record["planner"])
        # without a BFS depth to progress, prog-queue is the queue (asmwarp.sequence.plan_sequence)
        if record["parts"] > 2 and record["seq_planner"] == "random":
            name += " (random)"
    # rotational assemblies are always planned with torques, so only the others' rows say so
    return name + (" + rotation" if record["rotation"] and record["kind"] != ROTATIONAL else "")


@dataclass
class Table:
    """One table: a title, column names, and rows of (name, cells)."""

    title: str
    columns: list[str]
    rows: list[tuple[str, list[float | None]]]
    counts: list[tuple[str, list[int]]]
    """Runs behind each cell [-]."""
    digits: int = 1

    def cell(self, value: float | None) -> str:
        return EMPTY if value is None else f"{value:.{self.digits}f}"

    def markdown(self) -> str:
        head = "| Method | " + " | ".join(self.columns) + " |"
        rule = "|---|" + "---|" * len(self.columns)
        body = [f"| {name} | " + " | ".join(self.cell(v) for v in cells) + " |" for name, cells in self.rows]
        runs = [f"| {name} | " + " | ".join(str(c) for c in cells) + " |" for name, cells in self.counts]
        return "\n".join([f"### {self.title}", "", head, rule, *body, "", "Runs per cell:", "", head, rule, *runs])

    def csv(self) -> bytes:
        buf = io.StringIO()
        writer = csv.writer(buf)
        writer.writerow(["method", *self.columns, *(f"n_{c}" for c in self.columns)])
        for (name, cells), (_, counts) in zip(self.rows, self.counts):
            writer.writerow([name, *("" if v is None else f"{v:.6g}" for v in cells), *counts])
        return buf.getvalue().encode()


def _success(records: list[dict]) -> float | None:
    return 100.0 * float(np.mean([r["success"] for r in records])) if records else None


def _time_per_part(records: list[dict]) -> float | None:
    ok = [r["time_s"] / r["removed"] for r in records if r["success"] and r["removed"] > 0]
    return float(np.mean(ok)) if ok else None


def _by_method(records: list[dict]) -> dict[str, list[dict]]:
    out: dict[str, list[dict]] = {}
    for r in records:
        out.setdefault(method_name(r), []).append(r)
    return out


def _table(title: str, records: list[dict], columns: list[str], select, value, digits: int = 1) -> Table:
    rows, counts = [], []
    for name, recs in _by_method(records).items():
        cells = [[r for r in recs if select(r, c)] for c in columns]
        rows.append((name, [value(c) for c in cells]))
        counts.append((name, [len(c) for c in cells]))
    return Table(title, columns, rows, counts, digits)


def tables(records: list[dict], config: BenchConfig = BenchConfig()) -> list[Table]:
    """Tables 2, 3 and 4 of the paper from result records (``asmwarp.bench.read_results``)."""
    two = [r for r in records if r["kind"] in (TWO_PART, ROTATIONAL)]
    multi = [r for r in records if r["kind"] == MULTI_PART]

    def two_part_cell(r: dict, column: str) -> bool:
        if column == "Two-Part":
            return r["kind"] == TWO_PART
        if column == "Rotational":
            return r["kind"] == ROTATIONAL
        return r["kind"] == ROTATIONAL and r["category"] == column.lower()

    def size_cell(r: dict, column: str) -> bool:
        return column == "Overall" or size_class(r["parts"], config) == column.lower()

    sizes = [c.capitalize() for c in SIZE_CLASSES] + ["Overall"]
    return [
        _table("Table 2: two-part success rate (%)", two,
               ["Two-Part", *(c.capitalize() for c in ROTATION_COLUMNS), "Rotational"], two_part_cell, _success),
        _table("Table 3: multi-part success rate (%)", multi, sizes, size_cell, _success),
        _table("Table 4: mean time per removed part (s), successful multi-part runs", multi, sizes, size_cell,
               _time_per_part, digits=2),
    ]


def _plot(records: list[dict], config: BenchConfig) -> tuple[bytes, bytes]:
    """(success against budget, time-per-part histogram) as PNG bytes."""
    import matplotlib

    matplotlib.use("Agg")  # no display
    import matplotlib.pyplot as plt

    groups = _by_method(records)
    longest = max((r["time_s"] for r in records), default=1.0)
    budgets = np.geomspace(max(min((r["time_s"] for r in records if r["time_s"] > 0), default=0.1), 1e-3),
                           max(longest, 1e-2), config.budget_points)
    fig, ax = plt.subplots(figsize=(6, 4))
    for name, recs in groups.items():
        times = np.array([r["time_s"] for r in recs])
        ok = np.array([r["success"] for r in recs])
        ax.plot(budgets, [100.0 * np.mean(ok & (times <= t)) for t in budgets], label=name)
    ax.set(xscale="log", xlabel="time budget [s]", ylabel="success [%]", ylim=(0, 100),
           title="Success against time budget")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize="small")
    success_png = _png(fig)
    fig, ax = plt.subplots(figsize=(6, 4))
    per_part = {name: [r["time_s"] / r["removed"] for r in recs if r["success"] and r["removed"] > 0]
                for name, recs in groups.items()}
    values = [v for vs in per_part.values() for v in vs if v > 0]
    if values:
        bins = np.geomspace(min(values), max(max(values), min(values) * 1.01), config.histogram_bins)
        for name, vs in per_part.items():
            if vs:
                ax.hist(vs, bins=bins, histtype="step", label=name)
        ax.set_xscale("log")
        ax.legend(fontsize="small")
    ax.set(xlabel="time per removed part [s]", ylabel="runs", title="Time per removed part (successful runs)")
    hist_png = _png(fig)
    plt.close("all")
    return success_png, hist_png


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.tight_layout()
    fig.savefig(buf, format="png", dpi=120)
    return buf.getvalue()


def _records_csv(records: list[dict]) -> bytes:
    fields = ["run", "method", "assembly", "kind", "category", "parts", "seed", "status", "valid", "success",
              "removed", "time_s", "check_s", "max_time", "device", "grid_precision", "error"]
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=fields, extrasaction="ignore")
    writer.writeheader()
    for r in records:
        writer.writerow({**r, "run": run_name(r["planner"], r["seq_planner"], r["rotation"]),
                         "method": method_name(r), "error": r.get("error") or ""})
    return buf.getvalue().encode()


def write_report(log_dir: str | os.PathLike, out: str | os.PathLike | None = None, *,
                 config: BenchConfig = BenchConfig()) -> list[Path]:
    """Write ``report.md``, one CSV per table, ``results.csv`` and two PNG plots.

    Args:
        log_dir: a log folder of ``asmwarp bench`` (any number of runs).
        out: the output folder; default ``log_dir``.

    Returns:
        The files written.

    Raises:
        InputError: the folder holds no result record.
    """
    from asmwarp.assembly import InputError

    records = read_results(log_dir)
    if not records:
        raise InputError(log_dir, "holds no benchmark result (*.result.json); run 'asmwarp bench' first")
    out = Path(out or log_dir)
    made = tables(records, config)
    errors = [r for r in records if r["status"] == "error"]
    invalid = [r for r in records if r["status"] in PLAN_OK_STATUSES and not r["valid"]]
    lines = ["# asmwarp benchmark report", "",
             f"{len(records)} runs over {len({r['assembly'] for r in records})} assemblies; "
             f"{len(errors)} raised, {len(invalid)} claimed success but failed the check (counted as failures).",
             "", "![success against budget](success_vs_budget.png) ![time per part](time_per_part.png)", ""]
    for t in made:
        lines += [t.markdown(), ""]
    written = [atomic_write_bytes(out / "report.md", "\n".join(lines).encode())]
    for k, t in zip((2, 3, 4), made):
        written.append(atomic_write_bytes(out / f"table{k}.csv", t.csv()))
    written.append(atomic_write_bytes(out / "results.csv", _records_csv(records)))
    success_png, hist_png = _plot(records, config)
    written.append(atomic_write_bytes(out / "success_vs_budget.png", success_png))
    written.append(atomic_write_bytes(out / "time_per_part.png", hist_png))
    return written

"""The ``asmwarp`` command line's parser: one function per command, each adding its subparser
with its arguments; the commands themselves are ``asmwarp.cli``'s, passed in by name so that this
module imports none of them."""

from __future__ import annotations

import argparse
from collections.abc import Callable

from asmwarp.config import UP_AXES, GravityConfig, GridPrecision, QueueOrder, SequenceConfig
from asmwarp.planners import PLANNERS

ASSEMBLY_HELP = ("assembly folder (one mesh per part), a USD or STEP file (every Mesh or solid is a part), "
                 "or builtin:NAME")

EPILOG = """units: lengths are the input assembly's own units unless a flag says 'simulation units'
(the assembly normalised into a 10-unit cube); times are seconds; forces in simulation units.
examples:
  asmwarp demo
  asmwarp plan-path builtin:peg_in_hole --part peg --out plan.json && asmwarp check plan.json
  asmwarp prepare raw_assembly/ prepared/
"""

Commands = dict[str, Callable[[argparse.Namespace], int]]
"""A command function's name (``cmd_plan``) -> the function: parsed arguments -> exit code."""


def common(p, *, device=True):
    """--allow-open, and --device unless ``device`` is False."""
    p.add_argument("--allow-open", action="store_true", help="accept meshes that are not watertight")
    if device:
        p.add_argument("--device", default=None, help="cpu, cuda or cuda:N (default: cuda when present, else cpu)")

def run_options(p):
    """plan and plan-path: --quiet, --units."""
    p.add_argument("--quiet", action="store_true", help="no live status line on a terminal's stderr")
    p.add_argument("--units", default=None, help="length unit of an input that names none (a folder of meshes: "
                   "mm, cm, m, inch, ...), recorded in the plan for the USD export and the sheet")

def sim_options(p):
    """--cpu-threads, --grid-precision, --set."""
    p.add_argument("--cpu-threads", type=int, default=None,
                   help="host threads of a CPU planning step and SDF build (default 0: every core this process may use)")
    p.add_argument("--grid-precision", default=None, choices=GridPrecision.values(),
                   help="storage of the SDF grids the planning steps read: float16 halves their memory "
                        "(default float32)")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=VALUE",
                   help="change a planner parameter, SECTION.FIELD=VALUE with SECTION sim, sdf or search, and "
                   "sequence on plan (for example sim.dead_zone_fraction=0; repeatable; the check keeps the "
                   "defaults)")


def add_demo(sub, commands: Commands) -> None:
    """``asmwarp demo``."""
    p = sub.add_parser("demo", help="run the main job on a built-in example and check the plan")
    p.add_argument("--example", default="peg_in_hole", help="built-in assembly (default peg_in_hole)")
    p.add_argument("--out", default="demo_plan.json", help="plan file to write")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--device", default=None, help="cpu, cuda or cuda:N")
    p.set_defaults(func=commands["cmd_demo"])


def add_plan_path(sub, commands: Commands) -> None:
    """``asmwarp plan-path``."""
    p = sub.add_parser("plan-path", help="plan the removal of one part (paper Alg. 1)", epilog=EPILOG,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("assembly", help=ASSEMBLY_HELP)
    p.add_argument("--part", required=True, action="append", help="moving part id (repeat for a group)")
    p.add_argument("--rotation", action="store_true", help="12 actions (forces and torques) instead of 6 forces")
    p.add_argument("--planner", default="bfs", choices=sorted(PLANNERS),
                   help="path planner (default bfs, the paper's Alg. 1; the rest are baselines)")
    p.add_argument("--max-time", type=float, default=None, help="search budget [s] (default 120)")
    p.add_argument("--max-depth", type=int, default=None, help="maximum pushes along a path (default unlimited)")
    p.add_argument("--max-worlds", type=int, default=None, help="worlds per batch (default: one node's actions on "
                   "the CPU, a GPU's width on CUDA)")
    p.add_argument("--strict", action="store_true", help="stricter 'disassembled' test (bounding boxes apart)")
    run_options(p)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, help="plan file (JSON, schema asmwarp.plan/1)")
    p.add_argument("--usd", default=None, help="also write the plan as an animated USD stage (.usda text, "
                   ".usdc binary), both time ranges")
    common(p)
    sim_options(p)
    p.set_defaults(func=commands["cmd_plan_path"])


def add_plan(sub, commands: Commands) -> None:
    """``asmwarp plan``."""
    seq = SequenceConfig()
    p = sub.add_parser("plan", help="plan a whole assembly: one path search for two parts, the disassembly "
                       "sequence (paper Alg. 2) for more, then the assembly paths (Alg. 3)",
                       epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("assembly", help=ASSEMBLY_HELP)
    p.add_argument("--planner", default="bfs", choices=sorted(PLANNERS),
                   help="path planner of each removal (default bfs, the paper's; the rest are baselines)")
    p.add_argument("--seq-planner", default="prog-queue", choices=["prog-queue", "queue", "random"])
    p.add_argument("--rotation", action="store_true", help="try torques (12 actions) after forces (6) fail")
    p.add_argument("--path-time", type=float, default=seq.path_time, help=f"budget of one path search [s] (default {seq.path_time:g})")
    p.add_argument("--sequence-time", type=float, default=seq.sequence_time,
                   help=f"budget of the sequence [s] (default {seq.sequence_time:g})")
    p.add_argument("--max-worlds", type=int, default=None, help="worlds per batch")
    p.add_argument("--no-batched-probe", action="store_true", help="probe parts one at a time at depth 1")
    p.add_argument("--all-move", action="store_true", help="let the largest part move too (no fixed base)")
    p.add_argument("--queue-order", choices=QueueOrder.values(), default=seq.queue_order,
                   help="the order parts first enter the sequence planner's queue: smallest first, or shuffled "
                        "with --seed as the official code does (default %(default)s)")
    p.add_argument("--interlock", action="store_true", help="when no part nor rigid pair comes out, try pairs "
                   "with a different action on each part (paper §6.4; 138 joint actions per node, so slow on a CPU)")
    p.add_argument("--interlock-time", type=float, default=seq.interlock_time,
                   help=f"budget of one pair's interlocking search [s] (default {seq.interlock_time:g})")
    p.add_argument("--start-poses", default=None, help="JSON of part id -> 4x4 start pose (input units); "
                   "default: a grid beside the assembly, on its floor level")
    p.add_argument("--no-assembly", action="store_true", help="disassembly only: no assembly paths (Alg. 3)")
    p.add_argument("--rigid", action="append", default=[], metavar="PATTERN",
                   help="move the parts of each sub-assembly of a STEP product tree whose name matches this glob "
                        "as one body (a bought bearing); with no tree, the part ids that match; repeatable")
    add_gravity_options(p)
    run_options(p)
    p.add_argument("--strict", action="store_true", help="stricter 'disassembled' test (bounding boxes apart)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, help="plan file (JSON, schema asmwarp.plan/1)")
    p.add_argument("--usd", default=None, help="also write the plan as an animated USD stage (.usda text, "
                   ".usdc binary), both time ranges")
    common(p)
    sim_options(p)
    p.set_defaults(func=commands["cmd_plan"])


def add_gravity_options(p) -> None:
    """``plan --gravity`` and its options."""
    gravity = GravityConfig()
    p.add_argument("--gravity", action="store_true", help="a sequence whose every step stands on the ground under "
                   "gravity, with the fewest parts held (ASAP); each step's stability is re-simulated by the check")
    p.add_argument("--max-grippers", type=int, default=None,
                   help=f"with --gravity: grippers available, one for the moving part (default {gravity.max_grippers})")
    p.add_argument("--base-part", default=None, help="with --gravity: the part a fixture holds throughout; the "
                   "product then stays as assembled (default: none, every part rests on the ground)")
    p.add_argument("--up", default=None, choices=UP_AXES,
                   help=f"with --gravity: the assembled frame's up axis (default {gravity.up})")


def add_check(sub, commands: Commands) -> None:
    """``asmwarp check``."""
    p = sub.add_parser("check", help="re-check a plan with exact mesh distances (independent of the simulator)")
    p.add_argument("plan")
    p.add_argument("--assembly", default=None, help="assembly folder (default: the one the plan names)")
    p.add_argument("--max-grippers", type=int, default=None,
                   help=f"grippers a gravity-aware plan may use (default {GravityConfig().max_grippers})")
    p.set_defaults(func=commands["cmd_check"])


def add_export_usd(sub, commands: Commands) -> None:
    """``asmwarp export-usd``."""
    p = sub.add_parser("export-usd", help="write a plan as an animated USD stage: parts, motion paths, camera",
                       epilog="example:\n  asmwarp export-usd plan.json --out plan.usda --order disassembly",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("plan")
    p.add_argument("--out", required=True, help="USD file: .usda (text), .usdc or .usd (binary)")
    p.add_argument("--order", default="both", choices=["both", "disassembly", "assembly"],
                   help="time ranges to write: the removals, the assembly steps, or both one after the other "
                   "(default both; both is the removals alone for a plan without assembly steps)")
    p.add_argument("--assembly", default=None, help="assembly folder or USD file (default: the one the plan names)")
    p.add_argument("--meters-per-unit", type=float, default=None,
                   help="metres per input length unit [m], the stage's metersPerUnit (default: the unit the plan "
                        "recorded from a STEP or USD input, else 1: metres)")
    p.set_defaults(func=commands["cmd_export_usd"])


def add_instructions(sub, commands: Commands) -> None:
    """``asmwarp instructions``."""
    from asmwarp.instructions import EXAMPLE as INSTRUCTIONS_EXAMPLE
    from asmwarp.instructions import add_arguments as instructions_arguments

    p = sub.add_parser("instructions", help="an assembly instruction sheet of a plan: a bill of materials, then a "
                       "picture, directions and contacts per step (HTML and Markdown that work offline)",
                       epilog=INSTRUCTIONS_EXAMPLE, formatter_class=argparse.RawDescriptionHelpFormatter)
    instructions_arguments(p)
    p.set_defaults(func=commands["cmd_instructions"])


def add_bench(sub, commands: Commands) -> None:
    """``asmwarp bench``."""
    p = sub.add_parser("bench", help="plan every assembly of a dataset with one planner and several seeds; "
                       "resumable, on local processes or Ray",
                       epilog="example:\n  asmwarp bench data/ --planner bfs --seeds 0,1,2 --log-dir logs/ --workers 2"
                       "\n  asmwarp report logs/", formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("dataset", help="folder of assembly folders (any depth; truth.json gives the category)")
    p.add_argument("--planner", default="bfs", choices=sorted(PLANNERS))
    p.add_argument("--seq-planner", default="prog-queue", choices=["prog-queue", "queue", "random"],
                   help="sequence planner for three parts or more (default prog-queue)")
    p.add_argument("--rotation", action="store_true", help="try torques after forces fail")
    p.add_argument("--max-time", type=float, default=None, help="one budget for every task [s] (default: by kind, "
                   "below)")
    p.add_argument("--two-part-time", type=float, default=None, help="path budget of a two-part assembly [s] "
                   "(default 300, the paper's)")
    p.add_argument("--rotational-time", type=float, default=None, help="path budget of a rotational assembly [s] "
                   "(default 600)")
    p.add_argument("--sequence-time", type=float, default=None, help="budget of a multi-part sequence [s] "
                   "(default 7200)")
    p.add_argument("--path-time", type=float, default=None, help="budget of one path search in a sequence [s] "
                   "(default 120)")
    p.add_argument("--seeds", default="0", help="comma-separated seeds, one task each (default 0)")
    p.add_argument("--log-dir", required=True, help="plans and result records; re-running resumes")
    p.add_argument("--workers", type=int, default=None, help="local processes at once (default 1); batched: "
                   "worker processes beside the device (default 1.25 per core)")
    p.add_argument("--executor", default="auto", choices=["auto", "local", "batched", "ray"],
                   help="auto (default): batched on a GPU, else local; batched: every two-part search of the "
                   "dataset in one shared batch of worlds on the device, loading, checking and writing in "
                   "the worker processes")
    p.add_argument("--ray-address", default=None, help="Ray cluster address (default: start a local Ray)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--allow-open", action="store_true", help="accept meshes that are not watertight")
    p.add_argument("--device", default=None, help="cpu, cuda or cuda:N for every task (default: local, cuda "
                   "when present, else cpu; ray, cpu)")
    p.add_argument("--grid-precision", default=GridPrecision.FLOAT32, choices=GridPrecision.values(),
                   help="storage of every plan's SDF grids in its planning steps (default float32)")
    p.add_argument("--redo-errors", action="store_true", help="on resume, run the tasks recorded as errors again "
                   "(after fixing their input) and keep the rest")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=VALUE",
                   help="change a planner parameter, SECTION.FIELD=VALUE with SECTION sim, sdf, search or sequence "
                   "(for example sim.dead_zone_fraction=0 or sequence.queue_order=shuffled; repeatable; the check "
                   "keeps the defaults)")
    p.set_defaults(func=commands["cmd_bench"])


def add_report(sub, commands: Commands) -> None:
    """``asmwarp report``."""
    p = sub.add_parser("report", help="tables (paper Tables 2-4, Markdown and CSV) and plots of 'asmwarp bench' logs")
    p.add_argument("log_dir")
    p.add_argument("--out", default=None, help="output folder (default: the log folder)")
    p.set_defaults(func=commands["cmd_report"])


def add_render(sub, commands: Commands) -> None:
    """``asmwarp render``."""
    p = sub.add_parser("render", help="pictures with no display: a contact sheet of a plan's steps (and a GIF), "
                       "or an exploded view of an assembly",
                       epilog="examples:\n  asmwarp render plan.json --out steps.png --gif steps.gif\n"
                       "  asmwarp render builtin:stack --out exploded.png",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("source", help="a plan file (.json), or an " + ASSEMBLY_HELP)
    p.add_argument("--out", required=True, help="PNG file")
    p.add_argument("--gif", default=None, help="also an animated GIF of every frame (plans only)")
    p.add_argument("--phase", default="disassembly", choices=["disassembly", "assembly"],
                   help="which steps of a plan to draw (default disassembly)")
    p.add_argument("--assembly", default=None, help="assembly folder of a plan (default: the one the plan names)")
    p.add_argument("--size", type=int, nargs=2, default=None, metavar=("W", "H"), help="panel size [px]")
    p.add_argument("--columns", type=int, default=None, help="panels per row of a sheet")
    p.add_argument("--explode", type=float, default=None,
                   help="exploded view: parts pushed out by this multiple of their offset from the centre [-]")
    common(p)
    p.set_defaults(func=commands["cmd_render"])


def add_dataset(sub, commands: Commands) -> None:
    """``asmwarp dataset``."""
    from asmwarp.dataset import add_dataset_cli

    add_dataset_cli(sub)


def add_prepare(sub, commands: Commands) -> None:
    """``asmwarp prepare``."""
    p = sub.add_parser("prepare", help="the paper's dataset pre-processing (App. B.1) into the dataset layout")
    p.add_argument("src")
    p.add_argument("dst")
    for flag, what in [("watertight", "watertight check"), ("duplicates", "duplicate removal"),
                       ("overlap", "overlap > 10%% check"), ("thin", "thin-part check"),
                       ("connected", "largest connected subset"), ("normalize", "normalisation into a 10-unit box"),
                       ("subdivide", "subdivision to edges <= 0.5 (simulation units)")]:
        p.add_argument(f"--no-{flag}", action="store_true", help=f"skip the {what}")
    common(p, device=False)
    p.set_defaults(func=commands["cmd_prepare"])


def add_cache(sub, commands: Commands) -> None:
    """``asmwarp cache``."""
    p = sub.add_parser("cache", help="the SDF grid cache: where it is, its size and limit; prune it to the "
                       "limit, or clear it")
    p.add_argument("action", nargs="?", choices=("info", "prune", "clear"), default="info")
    p.set_defaults(func=commands["cmd_cache"])


def add_doctor(sub, commands: Commands) -> None:
    """``asmwarp doctor``."""
    p = sub.add_parser("doctor", help="what this installation runs on: versions of Python, Warp, NumPy and "
                       "trimesh, the CUDA driver and devices, the optional extras, the caches and their sizes")
    p.set_defaults(func=commands["cmd_doctor"])


def add_simulate(sub, commands: Commands) -> None:
    """``asmwarp simulate``."""
    p = sub.add_parser("simulate", help="push one part with a constant force/torque and print its motion")
    p.add_argument("assembly")
    p.add_argument("--part", required=True)
    p.add_argument("--force", type=float, nargs=3, default=[0.0, 0.0, 100.0], metavar=("FX", "FY", "FZ"),
                   help="the push as a linear acceleration of the part [simulation unit/s^2], whatever its "
                   "mass (as the official code; default 0 0 100)")
    p.add_argument("--torque", type=float, nargs=3, default=[0.0, 0.0, 0.0], metavar=("TX", "TY", "TZ"),
                   help="the turn as an angular acceleration about the centre of mass [rad/s^2], whatever "
                   "the part's inertia (the search's torque is 300)")
    p.add_argument("--steps", type=int, default=5, help="planning steps of 0.1 s")
    common(p)
    sim_options(p)
    p.set_defaults(func=commands["cmd_simulate"])


def build_parser(commands: Commands, version: str) -> argparse.ArgumentParser:
    """The ``asmwarp`` parser: every command's subparser, each dispatching to ``commands``."""
    parser = argparse.ArgumentParser(prog="asmwarp", description="Physics-based assembly planning by "
                                     "disassembly (Assemble Them All) on NVIDIA Warp.", epilog=EPILOG,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--verbose", action="store_true", help="show Warp's messages")
    parser.add_argument("--version", action="version", version=f"asmwarp {version}")
    sub = parser.add_subparsers(dest="command", required=True)
    for add in (
        add_demo, add_plan_path, add_plan, add_check, add_export_usd, add_instructions,
        add_bench, add_report, add_render, add_dataset, add_prepare, add_cache, add_doctor,
        add_simulate,
    ):
        add(sub, commands)
    return parser

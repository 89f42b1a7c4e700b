"""asmwarp: physics-based assembly planning by disassembly on NVIDIA Warp."""

from asmwarp.assembly import Assembly, InputError, Part, load_assembly
from asmwarp.check import check_plan
from asmwarp.config import (
    BenchConfig,
    CheckConfig,
    PlanConfig,
    PrepareConfig,
    SdfConfig,
    SearchConfig,
    SequenceConfig,
    SimConfig,
)
from asmwarp.disassembly import plan_part_removal, removal_plan
from asmwarp.prepare import prepare
from asmwarp.render import RenderConfig, render_exploded, render_plan_gif, render_plan_sheet
from asmwarp.search import PlanStatus
from asmwarp.sequence import plan_assembly, plan_sequence
from asmwarp.usd_export import UsdExportConfig, export_usd

__all__ = [
    "Assembly",
    "BenchConfig",
    "CheckConfig",
    "InputError",
    "Part",
    "PlanConfig",
    "PlanStatus",
    "PrepareConfig",
    "RenderConfig",
    "SdfConfig",
    "SearchConfig",
    "SequenceConfig",
    "SimConfig",
    "UsdExportConfig",
    "check_plan",
    "export_usd",
    "load_assembly",
    "plan_assembly",
    "plan_part_removal",
    "plan_sequence",
    "prepare",
    "removal_plan",
    "render_exploded",
    "render_plan_gif",
    "render_plan_sheet",
]
__version__ = "0.1.0"

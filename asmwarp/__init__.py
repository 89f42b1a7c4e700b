"""asmwarp: physics-based assembly planning by disassembly on NVIDIA Warp."""

from asmwarp.assembly import Assembly, InputError, Part, load_assembly
from asmwarp.check import check_plan
from asmwarp.config import CheckConfig, PlanConfig, PrepareConfig, SdfConfig, SearchConfig, SimConfig
from asmwarp.disassembly import plan_part_removal, removal_plan
from asmwarp.prepare import prepare
from asmwarp.search import PlanStatus
from asmwarp.usd_export import UsdExportConfig, export_usd

__all__ = [
    "Assembly",
    "CheckConfig",
    "InputError",
    "Part",
    "PlanConfig",
    "PlanStatus",
    "PrepareConfig",
    "SdfConfig",
    "SearchConfig",
    "SimConfig",
    "UsdExportConfig",
    "check_plan",
    "export_usd",
    "load_assembly",
    "plan_part_removal",
    "prepare",
    "removal_plan",
]
__version__ = "0.1.0"

"""asmwarp: physics-based assembly planning by disassembly on NVIDIA Warp."""

import importlib.util as _importlib_util
import sys as _sys
from pathlib import Path as _Path


def _source_kernels() -> None:
    """Let ``import asmwarp.kernels`` work from a source checkout too.

    An install maps the top-level ``kernels/`` folder to ``asmwarp.kernels`` (pyproject's
    package-dir). Python started in the checkout's root (``python -m asmwarp.cli``, or a Ray
    worker whose working directory is the driver's) imports this folder instead of the installed
    package, and the mapping is gone; this registers the checkout's ``kernels/`` under that name.
    """
    here = _Path(__file__).resolve().parent
    source = here.parent / "kernels"
    if "asmwarp.kernels" in _sys.modules or (here / "kernels").is_dir() or not (source / "__init__.py").is_file():
        return
    if _importlib_util.find_spec("asmwarp.kernels") is not None:  # an editable install's finder
        return
    spec = _importlib_util.spec_from_file_location("asmwarp.kernels", source / "__init__.py",
                                                   submodule_search_locations=[str(source)])
    module = _importlib_util.module_from_spec(spec)
    _sys.modules["asmwarp.kernels"] = module
    spec.loader.exec_module(module)


_source_kernels()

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
from asmwarp.plan import Plan, Step
from asmwarp.prepare import prepare
from asmwarp.render import RenderConfig, render_exploded, render_plan_gif, render_plan_sheet
from asmwarp.sequence import plan_assembly, plan_sequence
from asmwarp.status import Status
from asmwarp.usd_export import UsdExportConfig, export_usd

__all__ = [
    "Assembly",
    "BenchConfig",
    "CheckConfig",
    "InputError",
    "Part",
    "Plan",
    "PlanConfig",
    "Status",
    "Step",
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

"""asmwarp: physics-based assembly planning by disassembly on NVIDIA Warp."""

from asmwarp.assembly import Assembly, InputError, Part, load_assembly
from asmwarp.config import CheckConfig, PrepareConfig, SdfConfig, SearchConfig, SimConfig

__all__ = [
    "Assembly",
    "CheckConfig",
    "InputError",
    "Part",
    "PrepareConfig",
    "SdfConfig",
    "SearchConfig",
    "SimConfig",
    "load_assembly",
]
__version__ = "0.1.0"

"""Which pairs of each assembly overlap at rest, and by how much: the pairs whose dead zone the
planner widens (``SimConfig.overlap_dead_zone_fraction``, ``device_model.overlap_slack``).

    python benchmarks/overlap_at_rest.py FOLDER [FOLDER ...]

Prints one line an assembly: its deepest pairs (overlap at rest [sim unit], the grid's
measure, ``Scene.initial_penetration``) and how many pairs pass the dead zone and 0.005. An
assembly with none past the dead zone plans bit for bit as it did before the widening.
"""

from __future__ import annotations

import sys

from asmwarp.assembly import InputError, load_assembly
from asmwarp.config import SimConfig
from asmwarp.simulation import Scene

SHOWN = 0.001
"""Pairs overlapping more than this [unit] are listed."""
DEEP = 0.005
"""The second count's bound [unit]: SdfConfig.max_error, the most a grid may misread a contact."""


def main(folders: list[str]) -> int:
    dead_zone = SimConfig().dead_zone_fraction * SimConfig().collision_margin
    for path in folders:
        try:
            scene = Scene.build(load_assembly(path), device="cpu")
        except InputError as exc:
            print(path, "refused:", exc, flush=True)
            continue
        pen, ids = scene.initial_penetration, scene.part_ids
        pairs = sorted(((float(pen[i, j]), ids[i], ids[j]) for i in range(len(ids)) for j in range(i + 1, len(ids))
                        if pen[i, j] > SHOWN), reverse=True)
        print(path, "parts", len(ids), "pairs>0.001:", [(round(p, 4), a, b) for p, a, b in pairs[:6]],
              "n>0.0025:", sum(p > dead_zone for p, _, _ in pairs), "n>0.005:", sum(p > DEEP for p, _, _ in pairs),
              flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

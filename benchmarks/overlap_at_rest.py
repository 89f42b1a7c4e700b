"""Which pairs of each assembly overlap at rest, and by how much: the pairs whose dead zone the
planner widens (``SimConfig.overlap_dead_zone_fraction``, ``device_model.overlap_slack``).

    python benchmarks/overlap_at_rest.py FOLDER [FOLDER ...]

Prints one line an assembly: its deepest pairs (overlap at rest [sim unit], the grid's
measure, ``Scene.initial_penetration``), how many pairs the planner widens (``Model.pair_slack``
above 0) and how many overlap by more than ``SdfConfig.max_error``. An assembly with none widened
plans bit for bit as it did before the widening.
"""

from __future__ import annotations

import sys

import numpy as np

from asmwarp.assembly import InputError, load_assembly
from asmwarp.config import SdfConfig
from asmwarp.simulation import Scene

SHOWN = 0.001
"""Pairs overlapping more than this [unit] are listed."""


def main(folders: list[str]) -> int:
    deep = SdfConfig().max_error  # the most a grid may misread a contact
    for path in folders:
        try:
            scene = Scene.build(load_assembly(path), device="cpu")
        except InputError as exc:
            print(path, "refused:", exc, flush=True)
            continue
        pen, ids = scene.initial_penetration, scene.part_ids
        pairs = sorted(((float(pen[i, j]), ids[i], ids[j]) for i in range(len(ids)) for j in range(i + 1, len(ids))
                        if pen[i, j] > SHOWN), reverse=True)
        widened = int(np.count_nonzero(np.triu(scene.model.pair_slack.numpy()) > 0.0))
        print(path, "parts", len(ids), "pairs>0.001:", [(round(p, 4), a, b) for p, a, b in pairs[:6]],
              "widened:", widened, f"n>{deep:g}:", sum(p > deep for p, _, _ in pairs), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

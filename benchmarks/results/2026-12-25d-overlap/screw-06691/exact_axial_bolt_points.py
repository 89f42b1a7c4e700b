"""Exact depths (trimesh) of the fixed part's contact points in the moving part as it moves along z.

    python exact_axial_bolt_points.py FOLDER MOVING_INDEX

The fixed part's points within 0.5 of the moving part's centre of mass height; for each offset
dz [unit]: the deepest depth, the largest excess over a point's own rest depth, how many points
pass their rest depth by more than the dead zone (0.0025), and the worst point.
"""

import sys

import numpy as np
import trimesh

from asmwarp.assembly import load_assembly
from asmwarp.simulation import Scene

path, moving = sys.argv[1], int(sys.argv[2])
scene = Scene.build(load_assembly(path), device="cpu")
body, other = scene.bodies[moving], scene.bodies[1 - moving]
query = trimesh.proximity.ProximityQuery(trimesh.Trimesh(body.vertices, body.faces, process=False))
points = other.points[np.abs(other.points[:, 2] - body.com[2]) < 0.5]
rest = query.signed_distance(points)
print(f"rest max {rest.max():.4f} n {len(points)}")
for dz in np.arange(-0.012, 0.0041, 0.002):
    depth = query.signed_distance(points - [0.0, 0.0, dz])
    excess = depth - np.maximum(rest, 0.0)
    worst = int(np.argmax(excess))
    print(f"dz {dz:.4f} max depth {depth.max():.4f} max excess {excess.max():.4f}  n(excess>0.0025) "
          f"{(excess > 0.0025).sum()} at {points[worst].round(3)} rest {rest[worst]:.4f}", flush=True)

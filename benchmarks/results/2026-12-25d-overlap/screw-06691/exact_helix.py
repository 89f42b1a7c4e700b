"""Exact depths (trimesh) of the moving part's contact points in the other part along a helix.

    python exact_helix.py FOLDER MOVING_INDEX LEAD THETAS

For each angle theta [rad] of THETAS (comma-separated) about z through the moving part's centre
of mass, the axial offset near lead x theta [unit/rad x rad] that gives the least deepest depth of
every third contact point, that depth, and the largest excess over a point's own rest depth.
"""

import sys

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from asmwarp.assembly import load_assembly
from asmwarp.simulation import Scene

path, moving, lead = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
thetas = [float(x) for x in sys.argv[4].split(",")]
scene = Scene.build(load_assembly(path), device="cpu")
body, other = scene.bodies[moving], scene.bodies[1 - moving]
query = trimesh.proximity.ProximityQuery(trimesh.Trimesh(other.vertices, other.faces, process=False))
points, center = body.points[::3], body.com
rest = np.maximum(query.signed_distance(points), 0.0)
for theta in thetas:
    turn = Rotation.from_rotvec([0.0, 0.0, theta]).as_matrix()
    best = None
    for dz in np.linspace(-0.02, 0.02, 17):
        moved = (points - center) @ turn.T + center + [0.0, 0.0, lead * theta + dz]
        depth = np.maximum(query.signed_distance(moved), 0.0)
        best = min(best or (np.inf,), (depth.max(), (depth - rest).max(), lead * theta + dz))
    print(f"theta {theta:.2f}: min max depth {best[0]:.4f} (excess {best[1]:.4f}) at dz {best[2]:.4f}", flush=True)

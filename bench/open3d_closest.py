#!/usr/bin/env python3
"""Times Open3D's RaycastingScene.compute_closest_points on the same mesh and queries as
closest_point_bench (called by it when python3-open3d is installed).

usage: open3d_closest.py MESH.ply QUERIES.f32 REPS   -> one JSON line on stdout"""
import json
import sys
import time

import numpy as np
import open3d as o3d

mesh_path, query_path, reps = sys.argv[1], sys.argv[2], int(sys.argv[3])
legacy = o3d.io.read_triangle_mesh(mesh_path)
queries = np.fromfile(query_path, dtype=np.float32).reshape(-1, 3)
t0 = time.perf_counter()
scene = o3d.t.geometry.RaycastingScene()
scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(legacy))
q = o3d.core.Tensor(queries, dtype=o3d.core.Dtype.Float32)
# The BVH is committed lazily on the first query: time one tiny query as part of the build.
scene.compute_closest_points(q[:1])
build = time.perf_counter() - t0
times = []
for _ in range(reps):
    t0 = time.perf_counter()
    ans = scene.compute_closest_points(q)
    ans["points"].numpy()
    times.append(time.perf_counter() - t0)
times.sort()
pts = ans["points"].numpy()
dist = np.linalg.norm(pts - queries, axis=1)
print(json.dumps({"open3d_version": o3d.__version__, "build_s": build,
                  "query_s": times[len(times) // 2], "queries": int(queries.shape[0]),
                  "mean_distance": float(dist.mean())}))

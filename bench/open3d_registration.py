#!/usr/bin/env python3
"""Open3D baselines for registration_bench (when python3-open3d is installed): point-to-plane
registration_icp from a given start, and remove_radius_outlier, on the same data.

usage: open3d_registration.py MESH.ply SCAN.f32 START.txt RADIUS NB REPS -> one JSON line"""
import json
import sys
import time

import numpy as np
import open3d as o3d

mesh_path, scan_path, start_path = sys.argv[1], sys.argv[2], sys.argv[3]
radius, nb, reps = float(sys.argv[4]), int(sys.argv[5]), int(sys.argv[6])
mesh = o3d.io.read_triangle_mesh(mesh_path)
mesh.compute_triangle_normals()
mesh.compute_vertex_normals()
target = mesh.sample_points_uniformly(number_of_points=200000)
scan = np.fromfile(scan_path, dtype=np.float32).reshape(-1, 3).astype(np.float64)
source = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(scan))
start = np.loadtxt(start_path).reshape(4, 4)

times, result = [], None
for _ in range(reps):
    t0 = time.perf_counter()
    result = o3d.pipelines.registration.registration_icp(
        source, target, 1.0, start,
        o3d.pipelines.registration.TransformationEstimationPointToPlane(),
        o3d.pipelines.registration.ICPConvergenceCriteria(max_iteration=50))
    times.append(time.perf_counter() - t0)
times.sort()

ror_times = []
for _ in range(reps):
    t0 = time.perf_counter()
    _, kept = source.remove_radius_outlier(nb_points=nb, radius=radius)
    ror_times.append(time.perf_counter() - t0)
ror_times.sort()
print(json.dumps({
    "open3d_version": o3d.__version__,
    "icp_s": times[len(times) // 2],
    "T": np.asarray(result.transformation).reshape(-1).tolist(),
    "ror_s": ror_times[len(ror_times) // 2],
    "ror_kept": len(kept),
}))

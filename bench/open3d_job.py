#!/usr/bin/env python3
"""Open3D's bare steps of a repair job, for job_bench (when python3-open3d is installed), on the
job's own files: read both, radius outlier removal, the BVH (RaycastingScene), closest points of
every kept scan point, and 50 point-to-plane ICP iterations from identity against 200k mesh
samples (1 mm correspondence distance). No global registration, no segmentation, no volume.

usage: open3d_job.py MESH.stl SCAN.ply RADIUS NB -> one JSON line with seconds per step"""
import json
import sys
import time

import numpy as np
import open3d as o3d

mesh_path, scan_path, radius, nb = sys.argv[1], sys.argv[2], float(sys.argv[3]), int(sys.argv[4])
t = {}
t0 = time.perf_counter()
mesh = o3d.io.read_triangle_mesh(mesh_path)
scan = o3d.io.read_point_cloud(scan_path)
t["read_s"] = time.perf_counter() - t0

t0 = time.perf_counter()
kept, _ = scan.remove_radius_outlier(nb_points=nb, radius=radius)
t["radius_outlier_s"] = time.perf_counter() - t0

t0 = time.perf_counter()
scene = o3d.t.geometry.RaycastingScene()
scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh))
t["bvh_s"] = time.perf_counter() - t0

t0 = time.perf_counter()
query = o3d.core.Tensor(np.asarray(kept.points, dtype=np.float32))
scene.compute_closest_points(query)
t["closest_points_s"] = time.perf_counter() - t0

t0 = time.perf_counter()
mesh.compute_triangle_normals()
mesh.compute_vertex_normals()
target = mesh.sample_points_uniformly(number_of_points=200000)
o3d.pipelines.registration.registration_icp(
    kept, target, 1.0, np.identity(4),
    o3d.pipelines.registration.TransformationEstimationPointToPlane(),
    o3d.pipelines.registration.ICPConvergenceCriteria(max_iteration=50))
t["icp_s"] = time.perf_counter() - t0

t["total_s"] = sum(t.values())
t["open3d_version"] = o3d.__version__
t["kept_points"] = len(kept.points)
print(json.dumps(t))

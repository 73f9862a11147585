#!/usr/bin/python3
"""deviation.ply through an independent reader (Open3D's tensor PLY reader, Debian's
python3-open3d): `deltavol run --outputs ply` on a generated dented part, then every property
is read as a per-point attribute (what CloudCompare and MeshLab show as scalar fields) and
checked against report.json and the classes' definitions. usage: deviation_open3d_test.py DELTAVOL TMP"""
import json
import os
import shutil
import subprocess
import sys

import numpy as np
import open3d as o3d

deltavol, tmp = sys.argv[1], sys.argv[2]
case = os.path.join(tmp, "deviation-open3d")
shutil.rmtree(case, ignore_errors=True)
subprocess.run([deltavol, "synth", "--part", "box", "--size-mm", "30", "--max-edge-mm", "0.8",
                "--spacing-mm", "0.3", "--seed", "6", "--out", case], check=True,
               capture_output=True)
out = os.path.join(case, "result")
subprocess.run([deltavol, "run", "--outputs", "ply", "--mesh", os.path.join(case, "ref.stl"),
                "--scan", os.path.join(case, "scan.ply"), "--out", out], check=True,
               capture_output=True)
report = json.load(open(os.path.join(out, "report.json")))
pc = o3d.t.io.read_point_cloud(os.path.join(out, "deviation.ply"))
failures = []


def check(cond, what):
    if not cond:
        failures.append(what)


names = set(pc.point)
check({"positions", "colors", "signed_distance", "region", "class"} <= names,
      f"attributes: {sorted(names)}")
pos = pc.point["positions"].numpy()
d = pc.point["signed_distance"].numpy().ravel()
region = pc.point["region"].numpy().ravel()
cls = pc.point["class"].numpy().ravel()
colors = pc.point["colors"].numpy()
dev = report["deviation"]
check(len(pos) == dev["points"], f"{len(pos)} points, report {dev['points']}")
names5 = ["fit", "damaged", "excess", "noise", "outlier"]
counts = {n: int((cls == k).sum()) for k, n in enumerate(names5)}
check(counts == dev["classes"], f"class counts {counts} vs report {dev['classes']}")
low = report["segmentation"]["low_threshold_mm"]
check(bool(np.all(d[cls == 1] < -low)), "damaged points lie below the low threshold")
check(bool(np.all(region[cls == 1] >= 0)) and bool(np.all(region[cls == 0] == -1)),
      "damaged points carry a region, fitting points none")
check(counts["damaged"] > 0 and len(report["regions"]) == 1 and
      bool(np.all(region[cls == 1] == 0)), "one region with its damaged points")
check(colors.shape == (len(pos), 3), "a colour per point")
# Colours follow the stated map: the deepest points are the bluest.
deep = np.argmin(d)
check(int(colors[deep][2]) > int(colors[deep][0]), f"deepest point colour {colors[deep]}")
if failures:
    print("deviation.ply through Open3D:\n  " + "\n  ".join(failures))
    sys.exit(1)
print(f"deviation.ply through Open3D: {len(pos)} points, classes {counts}")

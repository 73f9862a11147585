#!/usr/bin/env python3
"""Regenerates examples/bracket: an L-bracket CAD mesh (20 triangles, binary STL) and a simulated
scan of it (XYZ text, mesh frame, mm) with 0.02 mm Gaussian noise, 1 % outliers and a spherical
dent of radius 6 mm, 1.5 mm deep, in the top of the horizontal flange at (35, 20, 8).

The dent's true volume is the spherical cap pi h^2 (3R - h) / 3 with R = 6, h = 1.5 mm:
pi * 2.25 * 16.5 / 3 = 38.877 mm^3 (for later use by `deltavol run`).
Pure Python, deterministic (seeded); run from the repository root."""
import math
import random
import struct

random.seed(20261213)
# L profile in the xz plane, extruded along y in [0, 40].
profile = [(0, 0), (60, 0), (60, 8), (8, 8), (8, 50), (0, 50)]
W = 40.0
tris = []
concave = 3  # fan the caps from the concave corner (8, 8)
for k in range(1, len(profile) - 1):
    a, b = profile[(concave + k) % 6], profile[(concave + k + 1) % 6]
    c = profile[concave]
    # cap at y = 0 faces -y, cap at y = W faces +y
    tris.append(((c[0], 0, c[1]), (a[0], 0, a[1]), (b[0], 0, b[1])))
    tris.append(((c[0], W, c[1]), (b[0], W, b[1]), (a[0], W, a[1])))
for i in range(6):
    (x0, z0), (x1, z1) = profile[i], profile[(i + 1) % 6]
    p00, p10, p11, p01 = (x0, 0, z0), (x1, 0, z1), (x1, W, z1), (x0, W, z0)
    tris.append((p00, p01, p11))
    tris.append((p00, p11, p10))


def sub(a, b):
    return [a[i] - b[i] for i in range(3)]


def cross(a, b):
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


# Orient outward: the profile polygon is counter-clockwise in (x, z), so check by volume sign.
vol = sum(
    sum(t[0][i] * cross(t[1], t[2])[i] for i in range(3)) for t in tris) / 6.0
if vol < 0:
    tris = [(t[0], t[2], t[1]) for t in tris]

with open("examples/bracket/ref.stl", "wb") as f:
    f.write(b"deltavol example L-bracket".ljust(80, b" "))
    f.write(struct.pack("<I", len(tris)))
    for t in tris:
        n = cross(sub(t[1], t[0]), sub(t[2], t[0]))
        ln = math.sqrt(sum(v * v for v in n)) or 1.0
        f.write(struct.pack("<3f", *[v / ln for v in n]))
        for p in t:
            f.write(struct.pack("<3f", *p))
        f.write(b"\0\0")

areas = [0.5 * math.sqrt(sum(v * v for v in cross(sub(t[1], t[0]), sub(t[2], t[0])))) for t in tris]
center, R, depth = (35.0, 20.0, 8.0), 6.0, 1.5
sphere_c = (center[0], center[1], center[2] + R - depth)  # sphere cutting 1.5 mm into z = 8
dent_r = math.sqrt(R * R - (R - depth) ** 2)
points = []
while len(points) < 4000:
    t = random.choices(tris, weights=areas)[0]
    u, v = random.random(), random.random()
    if u + v > 1:
        u, v = 1 - u, 1 - v
    p = [t[0][i] + u * (t[1][i] - t[0][i]) + v * (t[2][i] - t[0][i]) for i in range(3)]
    n = cross(sub(t[1], t[0]), sub(t[2], t[0]))
    ln = math.sqrt(sum(x * x for x in n))
    n = [x / ln for x in n]
    if abs(p[2] - 8.0) < 1e-9 and n[2] > 0.5 and math.hypot(p[0] - center[0], p[1] - center[1]) < dent_r:
        p[2] = sphere_c[2] - math.sqrt(R * R - (p[0] - center[0]) ** 2 - (p[1] - center[1]) ** 2)
    s = random.gauss(0, 0.02)
    points.append([p[i] + s * n[i] for i in range(3)])
for _ in range(40):  # 1 % outliers around the part
    points.append([random.uniform(-5, 65), random.uniform(-5, 45), random.uniform(-5, 55)])
random.shuffle(points)
with open("examples/bracket/scan.xyz", "w") as f:
    f.write("# deltavol example scan of examples/bracket/ref.stl (mm, mesh frame)\n")
    for p in points:
        f.write("%.4f %.4f %.4f\n" % tuple(p))

#!/usr/bin/env python3
"""Cross-section of a job for a person to look at: the CAD (grey), the registered scan points
(blue) and the delta shells (red) cut by the plane AXIS = VALUE, as a PNG.

Usage: scripts/cross-section.py CASE_DIR OUT_DIR AXIS VALUE [PNG] [--half-width MM]
  CASE_DIR: ref.stl and scan.ply (as `deltavol synth` writes them, or any STL + PLY)
  OUT_DIR:  the job's outputs (report.json with T_mesh_scan, region-<k>.stl)
Standard library only (PNG written with zlib)."""
import json, math, os, struct, sys, zlib


def read_stl(path):
    data = open(path, "rb").read()
    n = struct.unpack_from("<I", data, 80)[0]
    tris = []
    for k in range(n):
        v = struct.unpack_from("<12f", data, 84 + 50 * k)
        tris.append((v[3:6], v[6:9], v[9:12]))
    return tris


def read_ply_points(path):
    data = open(path, "rb").read()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode("ascii", "replace").splitlines()
    n, fmt, props = 0, "ascii", []
    for line in header:
        f = line.split()
        if f[:2] == ["element", "vertex"]:
            n = int(f[2])
        elif f[:1] == ["format"]:
            fmt = f[1]
        elif f[:1] == ["property"] and n and len(props) < 64:
            props.append(f[1])
    size = {"float": 4, "float32": 4, "double": 8, "float64": 8}
    if fmt == "ascii":
        lines = data[end:].decode().split("\n")
        return [tuple(map(float, l.split()[:3])) for l in lines[:n] if l.strip()]
    code = {"float": "f", "float32": "f", "double": "d", "float64": "d"}
    e = "<" if fmt == "binary_little_endian" else ">"
    rec = e + "".join(code[p] for p in props)
    step = struct.calcsize(rec)
    return [struct.unpack_from(rec, data, end + i * step)[:3] for i in range(n)]


def cut(tris, axis, value):
    """Segments where the plane axis = value cuts the triangles."""
    segs = []
    for t in tris:
        pts = []
        for i in range(3):
            a, b = t[i], t[(i + 1) % 3]
            da, db = a[axis] - value, b[axis] - value
            if (da < 0) != (db < 0):
                s = da / (da - db)
                pts.append(tuple(a[j] + s * (b[j] - a[j]) for j in range(3)))
        if len(pts) == 2:
            segs.append(pts)
    return segs


def main():
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    half = 1e9
    if "--half-width" in sys.argv:
        half = float(sys.argv[sys.argv.index("--half-width") + 1])
        args = [a for a in args if a != sys.argv[sys.argv.index("--half-width") + 1]]
    case, out, axis, value = args[0], args[1], "xyz".index(args[2]), float(args[3])
    png = args[4] if len(args) > 4 else os.path.join(out, "cross-section-%s%g.png" % (args[2], value))
    T = json.load(open(os.path.join(out, "report.json")))["registration"]["T_mesh_scan"]
    cad = cut(read_stl(os.path.join(case, "ref.stl")), axis, value)
    shells = []
    k = 0
    while os.path.exists(os.path.join(out, "region-%d.stl" % k)):
        shells += cut(read_stl(os.path.join(out, "region-%d.stl" % k)), axis, value)
        k += 1
    pts = []
    for p in read_ply_points(os.path.join(case, "scan.ply")):
        q = [sum(T[r][c] * p[c] for c in range(3)) + T[r][3] for r in range(3)]
        if abs(q[axis] - value) < 0.05:
            pts.append(q)
    h, v = [i for i in range(3) if i != axis]
    allp = [p for s in shells for p in s] or [p for s in cad for p in s]
    cx = sum(p[h] for p in allp) / len(allp)
    cy = sum(p[v] for p in allp) / len(allp)
    span = max(max(abs(p[h] - cx) for p in allp), max(abs(p[v] - cy) for p in allp)) * 1.3 + 0.5
    span = min(span, half)
    W = 1000
    img = bytearray(b"\xff" * (W * W * 3))
    def plot(x, y, c, r=0):
        i = int((x - cx + span) / (2 * span) * (W - 1))
        j = int((cy + span - y) / (2 * span) * (W - 1))
        for di in range(-r, r + 1):
            for dj in range(-r, r + 1):
                if 0 <= i + di < W and 0 <= j + dj < W:
                    o = 3 * ((j + dj) * W + i + di)
                    img[o:o + 3] = bytes(c)
    def line(a, b, c):
        n = int(max(abs(a[h] - b[h]), abs(a[v] - b[v])) / (2 * span) * W * 2) + 2
        for t in range(n + 1):
            s = t / n
            plot(a[h] + s * (b[h] - a[h]), a[v] + s * (b[v] - a[v]), c)
    for s in cad:
        line(s[0], s[1], (150, 150, 150))
    for p in pts:
        plot(p[h], p[v], (40, 90, 220), 1)
    for s in shells:
        line(s[0], s[1], (220, 30, 30))
    raw = b"".join(b"\x00" + bytes(img[3 * W * j:3 * W * (j + 1)]) for j in range(W))
    chunk = lambda t, d: struct.pack(">I", len(d)) + t + d + struct.pack(">I", zlib.crc32(t + d) & 0xffffffff)
    open(png, "wb").write(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", W, W, 8, 2, 0, 0, 0)) +
                          chunk(b"IDAT", zlib.compress(raw, 6)) + chunk(b"IEND", b""))
    print("%s: %d CAD, %d shell segments, %d scan points, %.1f mm across" % (png, len(cad), len(shells), len(pts), 2 * span))


main()

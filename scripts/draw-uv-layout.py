#!/usr/bin/env python3
"""Draws the UV layout of the face mesh's face primitive: the tile the maps
(hemoglobin, melanin, albedo) live in, as docs/CAPTURE.md shows it.

    scripts/draw-uv-layout.py [--mesh data/face/ict_face.gltf] [--size 1024]
                                    [--under ALBEDO.png] --out docs/img/uv_layout.png

Triangle edges are grey, the 68 Multi-PIE landmarks of nodes[0].extras red
(eye corners, nose, mouth: where a photo's features must land), the tile's
border black. --under puts an 8-bit sRGB PNG of the same layout (e.g.
`blush eval S.exr --albedo-preview A.png`) beneath the lines. Row 0 of the
picture is v = 0 (glTF's top-left origin), as in every map file. Python's
standard library only (zlib for the PNG); no numpy.
"""
import argparse
import json
import os
import struct
import sys
import zlib


def fail(msg):
    sys.stderr.write("draw-uv-layout.py: %s\n" % msg)
    sys.exit(1)


def accessor(gltf, buffers, index, want_type, want_comp):
    acc = gltf["accessors"][index]
    if acc["type"] != want_type or acc["componentType"] != want_comp:
        fail("accessor %d is %s/%d, expected %s/%d" % (index, acc["type"], acc["componentType"], want_type, want_comp))
    view = gltf["bufferViews"][acc["bufferView"]]
    ncomp = {"SCALAR": 1, "VEC2": 2, "VEC3": 3}[want_type]
    fmt, size = {5126: ("f", 4), 5123: ("H", 2), 5125: ("I", 4)}[want_comp]
    stride = view.get("byteStride", ncomp * size)
    data = buffers[view["buffer"]]
    start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
    if start + stride * (acc["count"] - 1) + ncomp * size > len(data):
        fail("accessor %d runs past its buffer" % index)
    out = []
    for i in range(acc["count"]):
        out.append(struct.unpack_from("<%d%s" % (ncomp, fmt), data, start + i * stride))
    return out


def read_png_rgb(path, size):
    """An 8-bit RGB or grey PNG, non-interlaced, resampled (nearest) to size²."""
    raw = open(path, "rb").read()
    if raw[:8] != b"\x89PNG\r\n\x1a\n":
        fail("%s: not a PNG" % path)
    pos, idat, w = 8, b"", 0
    while pos < len(raw):
        n, kind = struct.unpack(">I4s", raw[pos:pos + 8])
        body = raw[pos + 8:pos + 8 + n]
        if kind == b"IHDR":
            w, h, depth, ctype, _, _, interlace = struct.unpack(">IIBBBBB", body)
            if depth != 8 or ctype not in (0, 2, 6) or interlace:
                fail("%s: only 8-bit grey, RGB or RGBA PNGs without interlace" % path)
        elif kind == b"IDAT":
            idat += body
        pos += 12 + n
    bpp = {0: 1, 2: 3, 6: 4}[ctype]
    data = zlib.decompress(idat)
    rows, prev, p = [], bytearray(w * bpp), 0
    for _ in range(h):
        f = data[p]
        line = bytearray(data[p + 1:p + 1 + w * bpp])
        p += 1 + w * bpp
        for i in range(len(line)):
            a = line[i - bpp] if i >= bpp else 0
            b = prev[i]
            c = prev[i - bpp] if i >= bpp else 0
            if f == 1:
                line[i] = (line[i] + a) & 255
            elif f == 2:
                line[i] = (line[i] + b) & 255
            elif f == 3:
                line[i] = (line[i] + (a + b) // 2) & 255
            elif f == 4:
                pa, pb, pc = abs(b - c), abs(a - c), abs(a + b - 2 * c)
                line[i] = (line[i] + (a if pa <= pb and pa <= pc else b if pb <= pc else c)) & 255
        rows.append(line)
        prev = line
    img = bytearray(size * size * 3)
    for y in range(size):
        src = rows[y * h // size]
        for x in range(size):
            s = (x * w // size) * bpp
            rgb = src[s:s + 3] if bpp >= 3 else bytes([src[s]] * 3)
            # Lighten it so the lines stay readable on top.
            img[(y * size + x) * 3:(y * size + x) * 3 + 3] = bytes(128 + v // 2 for v in rgb)
    return img


def write_png(path, size, img):
    raw = b"".join(b"\x00" + bytes(img[y * size * 3:(y + 1) * size * 3]) for y in range(size))

    def chunk(kind, body):
        return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body) & 0xFFFFFFFF)

    png = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", size, size, 8, 2, 0, 0, 0))
    png += chunk(b"IDAT", zlib.compress(raw, 9)) + chunk(b"IEND", b"")
    tmp = path + ".tmp"
    with open(tmp, "wb") as f:
        f.write(png)
    os.replace(tmp, path)


def main():
    here = os.path.dirname(os.path.abspath(__file__))
    ap = argparse.ArgumentParser(description="Draw the face primitive's UV layout as a PNG.")
    ap.add_argument("--mesh", default=os.path.join(here, "..", "..", "data", "face", "ict_face.gltf"))
    ap.add_argument("--size", type=int, default=1024)
    ap.add_argument("--under", help="an sRGB PNG in the same UV layout to draw beneath the lines")
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    if not 64 <= a.size <= 8192:
        fail("--size %d is not in 64..8192" % a.size)
    if not a.out.lower().endswith(".png"):
        fail("--out %s must end in .png" % a.out)
    gltf = json.load(open(a.mesh))
    base = os.path.dirname(a.mesh)
    buffers = [open(os.path.join(base, b["uri"]), "rb").read() for b in gltf["buffers"]]
    prim = gltf["meshes"][0]["primitives"][0]  # the face: the maps' tile
    uv = accessor(gltf, buffers, prim["attributes"]["TEXCOORD_0"], "VEC2", 5126)
    idx = [i[0] for i in accessor(gltf, buffers, prim["indices"], "SCALAR", gltf["accessors"][prim["indices"]]["componentType"])]
    n = a.size
    img = read_png_rgb(a.under, n) if a.under else bytearray(b"\xff" * (n * n * 3))

    def px(x, y, rgb):
        if 0 <= x < n and 0 <= y < n:
            img[(y * n + x) * 3:(y * n + x) * 3 + 3] = rgb

    def line(p, q, rgb):
        (x0, y0), (x1, y1) = p, q
        steps = int(max(abs(x1 - x0), abs(y1 - y0), 1))
        for s in range(steps + 1):
            px(round(x0 + (x1 - x0) * s / steps), round(y0 + (y1 - y0) * s / steps), rgb)

    pts = [(u * (n - 1), v * (n - 1)) for u, v in uv]
    edges = set()
    for t in range(0, len(idx) - 2, 3):
        a0, a1, a2 = idx[t], idx[t + 1], idx[t + 2]
        for e in ((a0, a1), (a1, a2), (a2, a0)):
            edges.add((min(e), max(e)))
    grey = bytes((110, 110, 110))
    for i, j in edges:
        line(pts[i], pts[j], grey)
    for k in range(n):  # the tile's border
        for rgb_xy in ((k, 0), (k, n - 1), (0, k), (n - 1, k)):
            px(rgb_xy[0], rgb_xy[1], b"\x00\x00\x00")
    marks = gltf["nodes"][0].get("extras", {}).get("ict_landmarks_multipie68", [])
    for v in marks:
        cx, cy = round(pts[v][0]), round(pts[v][1])
        r = max(2, n // 256)
        for dy in range(-r, r + 1):
            for dx in range(-r, r + 1):
                px(cx + dx, cy + dy, b"\xd0\x10\x10")
    write_png(a.out, n, img)
    print("%s: %dx%d, %d triangles, %d edges, %d landmarks (face primitive of %s)"
          % (a.out, n, n, len(idx) // 3, len(edges), len(marks), os.path.relpath(a.mesh)))


if __name__ == "__main__":
    main()

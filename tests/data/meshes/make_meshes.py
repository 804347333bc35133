#!/usr/bin/python3
"""Writes the reader test corpus: a unit cube in every supported format and
variant (good/), and damaged files that each reader must refuse (bad/, with
the message each must produce in bad/EXPECT.tsv). Run from this folder;
the files are committed, so tests never need Python."""
import struct

V = [(x, y, z) for z in (-0.5, 0.5) for y in (-0.5, 0.5) for x in (-0.5, 0.5)]  # index = x + 2y + 4z
Q = [(0, 4, 6, 2), (1, 3, 7, 5), (0, 1, 5, 4), (2, 6, 7, 3), (0, 2, 3, 1), (4, 5, 7, 6)]  # outward quads
T = [t for q in Q for t in ((q[0], q[1], q[2]), (q[0], q[2], q[3]))]

def w(path, data, mode="w"):
    with open(path, mode) as f:
        f.write(data)

# --- good ---------------------------------------------------------------
obj = ["# a cube with quads, normals, texture coordinates and materials", "mtllib cube.mtl", "o cube"]
obj += ["v %g %g %g" % v for v in V] + ["vn 0 0 1", "vt 0 0", "usemtl wood", "s off"]
obj += ["f " + " ".join("%d//1" % (i + 1) for i in q) for q in Q[:3]]
obj += ["f " + " ".join("%d/1/1" % (i - 8) for i in q) for q in Q[3:]]  # negative indices
w("good/cube_quads.obj", "\n".join(obj) + "\n")
w("good/cube_crlf.obj", "\r\n".join(["v %g %g %g" % v for v in V] + ["f %d %d %d" % tuple(i + 1 for i in t) for t in T]) + "\r\n")
off = ["OFF", "# comment", "8 6 12"] + ["%g %g %g" % v for v in V] + ["4 " + " ".join(map(str, q)) + " 255 0 0" for q in Q]
w("good/cube.off", "\n".join(off) + "\n")
w("good/cube_counts_on_header.off", "OFF 8 12 0\n" + "\n".join("%g %g %g" % v for v in V) + "\n" + "\n".join("3 %d %d %d" % t for t in T) + "\n")
hdr = "ply\nformat %s 1.0\ncomment made by make_meshes.py\nelement vertex 8\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nelement face 6\nproperty list uchar int vertex_indices\nproperty float quality\nelement edge 1\nproperty int vertex1\nproperty int vertex2\nend_header\n"
w("good/cube_ascii.ply", hdr % "ascii" + "".join("%g %g %g 200\n" % v for v in V) + "".join("4 %d %d %d %d 0.5\n" % q for q in Q) + "0 1\n")
for name, fmt, e in (("cube_le.ply", "binary_little_endian", "<"), ("cube_be.ply", "binary_big_endian", ">")):
    body = b"".join(struct.pack(e + "fffB", *v, 200) for v in V)
    body += b"".join(struct.pack(e + "B4if", 4, *q, 0.5) for q in Q) + struct.pack(e + "ii", 0, 1)
    w("good/" + name, (hdr % fmt).encode() + body, "wb")
w("good/cube_double.ply", ("ply\nformat binary_little_endian 1.0\nelement vertex 8\nproperty double x\nproperty double y\nproperty double z\n"
                           "element face 12\nproperty list uchar uint vertex_index\nend_header\n").encode()
  + b"".join(struct.pack("<ddd", *v) for v in V) + b"".join(struct.pack("<B3I", 3, *t) for t in T), "wb")
stl = ["solid cube"]
for t in T:
    stl += ["  facet normal 0 0 0", "    outer loop"] + ["      vertex %g %g %g" % V[i] for i in t] + ["    endloop", "  endfacet"]
w("good/cube_ascii.stl", "\n".join(stl + ["endsolid cube"]) + "\n")
w("good/cube_binary.stl", b"solid but binary (header text may say solid)".ljust(80, b" ") + struct.pack("<I", len(T))
  + b"".join(struct.pack("<3f", 0, 0, 0) + b"".join(struct.pack("<3f", *V[i]) for i in t) + b"\0\0" for t in T), "wb")

# --- bad ------------------------------------------------------------------
cube_obj = ["v %g %g %g" % v for v in V] + ["f %d %d %d" % tuple(i + 1 for i in t) for t in T]
bad = []
def b(name, data, expect, mode="w"):
    w("bad/" + name, data, mode)
    bad.append((name, expect))
b("nan.obj", "v 0 0 0\nv nan 1 0\nv 0 0 1\nf 1 2 3\n", "line 2: vertex coordinate is NaN")
b("inf.off", "OFF\n3 1 0\n0 0 0\ninf 0 0\n0 1 0\n3 0 1 2\n", "line 4: vertex coordinate is NaN, infinite")
b("index-out-of-range.obj", "\n".join(cube_obj[:8]) + "\nf 1 2 9\n", "line 9: face index 9 out of range (8 vertices so far)")
b("zero-index.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n", "line 4: face index 0 out of range")
b("one-vertex-face.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1\n", "line 4: a face needs at least 3 vertices, it has 1")
b("bad-vertex.obj", "v 0 0\nf 1 1 1\n", "line 1: a vertex needs three numbers")
b("no-faces.obj", "v 0 0 0\nv 1 0 0\n", "no faces")
b("huge-count.off", "OFF\n8 2000000000 0\n" + "\n".join("%g %g %g" % v for v in V) + "\n", "cannot fit in a")
b("negative-index.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 -1 2\n", "line 6: face index -1 out of range")
b("truncated.off", "OFF\n8 12 0\n" + "\n".join("%g %g %g" % v for v in V) + "\n3 0 1 2\n", "truncated: 8 of 8 vertices and 1 of 12 faces")
b("no-header.off", "8 12 0\n", "not an OFF file")
b("wrong-magic.ply", "plx\nformat ascii 1.0\nend_header\n", "wrong magic")
b("huge-count.ply", "ply\nformat binary_little_endian 1.0\nelement vertex 8\nproperty float x\nproperty float y\nproperty float z\nelement face 2000000000\nproperty list uchar int vertex_indices\nend_header\n".encode() + b"\0" * 96, "element face claims 2000000000 items", "wb")
b("truncated-binary.ply", ("ply\nformat binary_little_endian 1.0\nelement vertex 8\nproperty float x\nproperty float y\nproperty float z\nend_header\n").encode() + b"\0" * 90, "byte offset", "wb")
b("index-range.ply", "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n", "face 0: vertex index 7 out of range")
b("no-end-header.ply", "ply\nformat ascii 1.0\nelement vertex 3\n", "no end_header")
b("missing-z.ply", "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nelement face 0\nproperty list uchar int vertex_indices\nend_header\n0 0\n", "vertex element lacks x, y or z")
b("bad-type.ply", "ply\nformat ascii 1.0\nelement vertex 1\nproperty quaternion x\nend_header\n", "unknown property type 'quaternion'")
b("short-line.ply", "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 0\n1 1\n", "element vertex item 1 has too few values")
b("garbage.stl", b"\x00\x01\x02garbage that is not an STL file at all" * 3, "not an STL file", "wb")
b("short-binary.stl", b" " * 80 + struct.pack("<I", 1000) + b"\0" * 100, "not an STL file", "wb")
b("four-vertex-facet.stl", "solid x\nfacet normal 0 0 0\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex 0 1 0\nvertex 1 1 0\nendloop\nendfacet\nendsolid\n", "line 7: more than 3 vertices in a facet")
b("unknown-format.xyz", "0 0 0\n", "unknown mesh format")
b("empty.ply", "", "wrong magic")
# found by fuzzing: items without properties take no bytes, so the count is no bound on the work
b("propertyless-element.ply", "ply\nformat binary_little_endian 1.0\nelement junk 2000000000\nend_header\n".encode(), "no vertices", "wb")
w("bad/EXPECT.tsv", "file\tmessage\n" + "".join("%s\t%s\n" % x for x in bad))

"""Peer for bench_extract: dense occupancy decoding of a (res+1)^3 grid in
PyTorch CPU (grid_sample on the three planes, Fourier features, the MLP)
followed by scikit-image's marching cubes at 0.5, the way a Python pipeline
without hierarchical decoding meshes a triplane.

usage: peer_extract.py FILE.h5 RES THREADS -> one line: decode_s mc_s faces"""
import math
import sys
import time

import h5py
import numpy as np
import torch
import torch.nn.functional as F
from skimage.measure import marching_cubes

path, res, threads = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
torch.set_num_threads(threads)
with h5py.File(path, "r") as f:
    planes = torch.from_numpy(f["planes"][()])
    w = {k: torch.from_numpy(f["decoder"][k][()]) for k in f["decoder"].keys()}
basis = w["fourier.basis"]
layers = [(w[f"{n}.weight"], w[f"{n}.bias"]) for n in ("fc1", "fc2", "fc3", "out")]
axes = [(0, 1), (0, 2), (1, 2)]
n1 = res + 1
lin = torch.linspace(-0.55, 0.55, n1)


def decode(pts):
    P = pts.shape[0]
    feat = 0
    for k, (a, b) in enumerate(axes):
        g = torch.stack([pts[:, b], pts[:, a]], dim=-1).view(1, 1, P, 2) / 0.55
        feat = feat + F.grid_sample(planes[k][None], g, mode="bilinear", padding_mode="zeros", align_corners=True)[0, :, 0, :].t()
    z = 2 * math.pi * feat @ basis
    h = torch.cat([torch.sin(z), torch.cos(z)], dim=-1)
    for i, (W, bias) in enumerate(layers):
        h = h @ W.t() + bias
        if i < 3:
            h = torch.relu(h)
    return h[:, 0]


t0 = time.perf_counter()
vol = np.empty((n1, n1, n1), dtype=np.float32)  # [z][y][x]
with torch.no_grad():
    xs, ys = lin.repeat(n1), lin.repeat_interleave(n1)  # x fastest
    for i in range(n1):  # one z-slab at a time
        pts = torch.stack([xs, ys, torch.full((n1 * n1,), float(lin[i]))], dim=1)
        # in chunks whose activations stay under the malloc mmap threshold (no page-fault storm)
        vol[i] = torch.cat([decode(c) for c in pts.split(16384)]).view(n1, n1).numpy()
t1 = time.perf_counter()
verts, faces, _, _ = marching_cubes(vol, 0.5)
t2 = time.perf_counter()
print(f"{t1 - t0:.4f} {t2 - t1:.4f} {len(faces)}")

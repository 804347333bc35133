"""Peer for bench_fit: the occupancy decoder of DESIGN §3 in PyTorch CPU
(grid_sample on the three planes, Fourier features, three FC + ReLU, one
output), a fitting step = forward, MSE, backward to planes and MLP, Adam.

usage: peer_fit.py THREADS C R M H P -> seconds per step (best of several)"""
import math
import sys
import time

import torch
import torch.nn as nn
import torch.nn.functional as F

threads, C, R, M, H, P = (int(a) for a in sys.argv[1:7])
torch.set_num_threads(threads)
torch.manual_seed(0)
planes = (torch.randn(3, C, R, R) * 0.1).requires_grad_(True)
basis = torch.randn(C, M)
mlp = nn.Sequential(nn.Linear(2 * M, H), nn.ReLU(), nn.Linear(H, H), nn.ReLU(), nn.Linear(H, H), nn.ReLU(), nn.Linear(H, 1))
opt = torch.optim.Adam([planes] + list(mlp.parameters()), lr=1e-3)
pts = torch.rand(P, 3) * 1.1 - 0.55
occ = (pts.norm(dim=1) < 0.4).float()
axes = [(0, 1), (0, 2), (1, 2)]
grids = [torch.stack([pts[:, b], pts[:, a]], dim=-1).view(1, 1, P, 2) / 0.55 for a, b in axes]


def step():
    opt.zero_grad(set_to_none=True)
    feat = 0
    for k in range(3):
        feat = feat + F.grid_sample(planes[k][None], grids[k], mode="bilinear", padding_mode="zeros", align_corners=True)[0, :, 0, :].t()
    z = 2 * math.pi * feat @ basis
    y = mlp(torch.cat([torch.sin(z), torch.cos(z)], dim=-1))[:, 0]
    F.mse_loss(y, occ).backward()
    opt.step()


for _ in range(3):
    step()
best = 1e30
for _ in range(20):
    t0 = time.perf_counter()
    step()
    best = min(best, time.perf_counter() - t0)
print(best)

"""Peer for bench_translate: one guided reverse step of translate in
PyTorch CPU (Debian's python3-torch) at the demo's sizes: the target UNet's
epsilon (no grad), the classifier's cross-entropy and its gradient to the
input (autograd), the structure loss through avg_pool2d + nearest
interpolate and its gradient, and the ancestral update.

usage: peer_translate.py THREADS -> one line: step_s (best of a few runs after a warm-up)"""
import math
import os
import sys
import time

import torch
import torch.nn.functional as F

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "reference"))
from gd_models import EncoderUNet, UNet  # noqa: E402

threads = int(sys.argv[1])
torch.set_num_threads(threads)
torch.manual_seed(0)
B, C, R, k = 4, 4, 32, 4
model = UNet(C, C, mc=32, mult=(1, 2), nres=1, attn_ds=(4,), head_ch=32, ss=True, updown=False, cross=True).eval()
cls = EncoderUNet(C, 2, mc=32, mult=(1, 2), nres=1, attn_ds=(4,), head_ch=32, ss=True, updown=True, cross=True, image_size=R).eval()
for p in list(model.parameters()) + list(cls.parameters()):
    p.requires_grad_(False)
y = torch.randn(3 * B, C, R, R)
ref = torch.randn(3 * B, C, R // k, R // k)
t = torch.full((B,), 300.0)
label = torch.ones(B, dtype=torch.long)
beta = 0.006
c1, c2, var = 0.01, 0.99, 0.005


def step():
    x = y.clone().requires_grad_(True)
    loss = F.cross_entropy(cls(x, t), label, reduction="sum")
    g = torch.autograd.grad(loss, x)[0]
    x2 = y.clone().requires_grad_(True)
    d = F.interpolate(F.avg_pool2d(x2, k) - ref, scale_factor=k, mode="nearest")
    g2 = torch.autograd.grad((d * d).sum(), x2)[0]
    with torch.no_grad():
        yg = y - 0.2 * g - 1.0 * g2
        eps = model(yg, t)
        x0 = (yg * math.sqrt(1 / 0.3) - eps * math.sqrt(1 / 0.3 - 1)).clamp(-1, 1)
        return c1 * x0 + c2 * yg + math.sqrt(var) * torch.randn_like(yg)


step()
best = 1e30
for _ in range(5):
    t0 = time.perf_counter()
    step()
    best = min(best, time.perf_counter() - t0)
print(f"{best:.6f}")

"""Peer for bench_unet: the same UNet in PyTorch CPU (Debian's python3-torch).

usage: peer_unet.py CONFIG THREADS [mean]  -> one line:
  forward_s step_s minor_faults_per_step peak_rss_mb
Times are the best of a few runs after a warm-up (with `mean`: the mean of
three times as many, as the contended bench line measures both sides); a
training step is forward, MSE, backward and an Adam update."""
import os
import resource
import sys
import time

import torch

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "reference"))
from gd_models import UNet  # noqa: E402

CONFIGS = {
    "A": dict(B=4, R=32, kw=dict(mc=64, mult=(1, 2, 2), nres=2, attn_ds=(2, 4), head_ch=32, ss=True, updown=False)),
    "B": dict(B=4, R=64, kw=dict(mc=64, mult=(1, 2, 2, 4), nres=2, attn_ds=(4, 8), head_ch=32, ss=True, updown=False)),
    "demo_concat": dict(B=16, R=32, cross=False, C=4, kw=dict(mc=32, mult=(1, 2), nres=1, attn_ds=(4,), head_ch=32, ss=True, updown=False)),
    "demo_cross": dict(B=16, R=32, cross=True, C=4, kw=dict(mc=32, mult=(1, 2), nres=1, attn_ds=(4,), head_ch=32, ss=True, updown=False)),
}

name, threads = sys.argv[1], int(sys.argv[2])
cfg = CONFIGS[name]
torch.set_num_threads(threads)
torch.manual_seed(0)
cross, C = cfg.get("cross", False), cfg.get("C", 32)
cin = C if cross else 3 * C
n = cfg["B"] * (3 if cross else 1)
model = UNet(cin, cin, cross=cross, **cfg["kw"])
x = torch.randn(n, cin, cfg["R"], cfg["R"])
target = torch.randn_like(x)
t = torch.rand(cfg["B"]) * 1000
opt = torch.optim.Adam(model.parameters(), lr=1e-4)
reps = 3 if name in ("A", "demo_concat", "demo_cross") else 2
use_mean = len(sys.argv) > 3 and sys.argv[3] == "mean"
if use_mean:
    reps *= 3


def forward():
    with torch.no_grad():
        model(x, t)


def step():
    opt.zero_grad(set_to_none=True)
    loss = torch.nn.functional.mse_loss(model(x, t), target)
    loss.backward()
    opt.step()


def best(fn):
    fn()
    b, total = 1e30, 0.0
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        dt = time.perf_counter() - t0
        b, total = min(b, dt), total + dt
    return total / reps if use_mean else b


tf = best(forward)
f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
ts = best(step)
faults = (resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0) / (reps + 1)
print(tf, ts, faults, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)

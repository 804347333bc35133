"""Peer for bench_nn: PyTorch CPU (Debian's python3-torch) on the same
conv shape; prints the best seconds of a forward 3x3 convolution."""
import sys
import time

import torch
import torch.nn.functional as F

B, C, H, O, threads = (int(a) for a in sys.argv[1:6])
torch.set_num_threads(threads)
x, w, b = torch.randn(B, C, H, H), torch.randn(O, C, 3, 3), torch.randn(O)
with torch.no_grad():
    for _ in range(3):
        F.conv2d(x, w, b, padding=1)
    best = 1e30
    for _ in range(10):
        t0 = time.perf_counter()
        F.conv2d(x, w, b, padding=1)
        best = min(best, time.perf_counter() - t0)
print(best)

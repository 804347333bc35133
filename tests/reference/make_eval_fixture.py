#!/usr/bin/python3
"""Fixture for the Fréchet distance: two random feature sets with
correlated, non-commuting covariances, and the distance as the FID
reference code computes it (numpy moments, scipy.linalg.sqrtm)."""
import numpy as np
from scipy import linalg

rng = np.random.default_rng(7)
d, na, nb = 12, 40, 33
a = rng.normal(size=(na, d)) @ rng.normal(size=(d, d)) + 0.3
b = rng.normal(size=(nb, d)) @ rng.normal(size=(d, d)) * 0.7 - 0.2
a = a.astype(np.float32)
b = b.astype(np.float32)
ma, mb = a.astype(np.float64).mean(0), b.astype(np.float64).mean(0)
sa, sb = np.cov(a.astype(np.float64), rowvar=False), np.cov(b.astype(np.float64), rowvar=False)
covmean, _ = linalg.sqrtm(sa @ sb, disp=False)
fd = float(((ma - mb) ** 2).sum() + np.trace(sa) + np.trace(sb) - 2 * np.trace(covmean.real))
with open("tests/data/eval/frechet.txt", "w") as f:
    f.write("# d na nb, then a's rows, b's rows, then the distance (make_eval_fixture.py)\n")
    f.write(f"{d} {na} {nb}\n")
    for row in np.vstack([a, b]):
        f.write(" ".join(repr(float(x)) for x in row) + "\n")
    f.write(repr(fd) + "\n")
print("fd", fd)

"""Peers for bench_geom, run with Debian's Python (numpy, scipy, scikit-image).

Inputs are raw little-endian float32 files written by bench_geom; each
command prints one number: the best wall time in seconds (per call, or per
pair for mmd_pairs)."""
import sys
import time

import numpy as np


def best(fn, reps):
    fn()  # warm-up: imports, caches, page faults
    t = 1e30
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        t = min(t, time.perf_counter() - t0)
    return t


def load(path, shape):
    return np.fromfile(path, dtype="<f4").reshape(shape)


def mc(path, n):
    from skimage.measure import marching_cubes
    vol = load(path, (n, n, n))
    return best(lambda: marching_cubes(vol, 0.0), 3)


def chamfer_tree(a, b):
    from scipy.spatial import cKDTree
    da, _ = cKDTree(b).query(a)
    db, _ = cKDTree(a).query(b)
    return float(np.mean(da * da) + np.mean(db * db))


def chamfer(path_a, path_b, n):
    a, b = load(path_a, (n, 3)), load(path_b, (n, 3))
    return best(lambda: chamfer_tree(a, b), 10)


def mmd_pairs(path_q, path_r, n, pairs):
    """Seconds per (query, reference) Chamfer with cKDTree, the way an
    evaluation script without pruning computes MMD: every pair."""
    q, r = load(path_q, (-1, n, 3)), load(path_r, (-1, n, 3))
    def run():
        for k in range(pairs):
            chamfer_tree(q[k % len(q)], r[k % len(r)])
    return best(run, 1) / pairs


if __name__ == "__main__":
    cmd, args = sys.argv[1], sys.argv[2:]
    if cmd == "mc":
        print(mc(args[0], int(args[1])))
    elif cmd == "chamfer":
        print(chamfer(args[0], args[1], int(args[2])))
    elif cmd == "mmd_pairs":
        print(mmd_pairs(args[0], args[1], int(args[2]), int(args[3])))
    else:
        sys.exit("unknown command " + cmd)

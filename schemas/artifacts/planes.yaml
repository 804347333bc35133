# planes — normalized triplanes, ready for diffusion training (docs/conventions.md §2).
kind: planes
form: folder
required: [planes.h5]
files:
  planes.h5: >-
    /planes float32 [N, 3, C, R, R] scaled so [lo, hi] maps to [-1, 1] per
    channel, /ids, /domains, /splits, /stats/{mean, std, lo, hi} [C] (what
    inverts the scaling: x = lo + (y + 1) / 2 * (hi - lo)), /smoothed [N]
    (values replaced per shape), /decoder/<name> (the decoder of the fit),
    root attributes R, C, fourier_features, hidden, bound, loss, plane_order,
    k, threshold, smooth, stats_shapes

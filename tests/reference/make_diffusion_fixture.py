#!/usr/bin/python3
"""The diffusion fixture (tests/data/nn/diffusion.h5): guided-diffusion's
GaussianDiffusion arithmetic evaluated in numpy float64, independently of
the C code, at t in {0, 1, 2, 10, 500, 999} (guided-diffusion's indices),
for the linear schedule at T = 1000 and T = 50.

For each T: betas, alphas_cumprod, posterior_variance,
posterior_log_variance_clipped, posterior_mean_coef1/2, the "large"
variance; and for a fixed x0, x_t, eps: the predicted x0 (clipped), the
posterior mean, p_mean (small) and the DDIM step output for eta 0 and the
DDIM mean for eta 0.5 with its sigma, between t and t - 7. The
parameterisations: the v target, the eps a sampler derives from an x0
prediction (guided-diffusion's _predict_eps_from_xstart) and from a v
prediction (diffusers' v_prediction: x0 = sqrt(abar) x_t - sqrt(1 - abar) v,
then eps from that x0), and the Min-SNR-5 loss weights of eps, x0 and v.

    /usr/bin/python3 tests/reference/make_diffusion_fixture.py
"""
import h5py
import numpy as np
import torch
import torch.nn.functional as F


def schedule(T):
    scale = 1000 / T
    betas = np.linspace(scale * 0.0001, scale * 0.02, T, dtype=np.float64)
    alphas = 1.0 - betas
    ac = np.cumprod(alphas, axis=0)
    ac_prev = np.append(1.0, ac[:-1])
    post_var = betas * (1.0 - ac_prev) / (1.0 - ac)
    post_log = np.log(np.append(post_var[1], post_var[1:]))
    c1 = betas * np.sqrt(ac_prev) / (1.0 - ac)
    c2 = (1.0 - ac_prev) * np.sqrt(alphas) / (1.0 - ac)
    large = np.append(post_var[1], betas[1:])
    return dict(betas=betas, alphas_cumprod=ac, posterior_variance=post_var, posterior_log_variance_clipped=post_log,
                posterior_mean_coef1=c1, posterior_mean_coef2=c2, large_variance=large)


def main():
    rng = np.random.default_rng(12)
    n = 64
    x0 = rng.uniform(-0.9, 0.9, n)
    xt = rng.normal(size=n) * 1.3
    eps = rng.normal(size=n)
    with h5py.File("tests/data/nn/diffusion.h5", "w") as f:
        f["x0"] = x0.astype(np.float32)
        f["xt"] = xt.astype(np.float32)
        f["eps"] = eps.astype(np.float32)
        # the float32 inputs as the C code sees them
        x0, xt, eps = (a.astype(np.float32).astype(np.float64) for a in (x0, xt, eps))
        for T in (1000, 50):
            s = schedule(T)
            g = f.create_group(f"T{T}")
            for k, v in s.items():
                g[k] = v
            ts = [t for t in (0, 1, 2, 10, 500, 999) if t < T]
            g["t"] = np.array(ts, dtype=np.int32)
            ac = s["alphas_cumprod"]
            for t in ts:
                h = g.create_group(f"at{t}")
                px0 = np.sqrt(1.0 / ac[t]) * xt - np.sqrt(1.0 / ac[t] - 1) * eps
                px0 = np.clip(px0, -1, 1)
                h["pred_x0"] = px0
                h["posterior_mean_given_x0"] = s["posterior_mean_coef1"][t] * x0 + s["posterior_mean_coef2"][t] * xt
                h["p_mean"] = s["posterior_mean_coef1"][t] * px0 + s["posterior_mean_coef2"][t] * xt
                # DDIM (guided-diffusion ddim_sample on a respaced schedule) from t to t - 7 (or to x0)
                tp = t - 7
                ac_prev = ac[tp] if tp >= 0 else 1.0
                e = (np.sqrt(1.0 / ac[t]) * xt - px0) / np.sqrt(1.0 / ac[t] - 1)
                for eta, name in ((0.0, "ddim_eta0"), (0.5, "ddim_eta05_mean")):
                    sigma = eta * np.sqrt((1 - ac_prev) / (1 - ac[t])) * np.sqrt(1 - ac[t] / ac_prev)
                    h[name] = px0 * np.sqrt(ac_prev) + np.sqrt(1 - ac_prev - sigma ** 2) * e
                    if eta > 0:
                        h["ddim_eta05_sigma"] = np.array([sigma])
                # the parameterisations, with x0 / eps as the clean planes and the noise, xt as the network's input
                h["v_target"] = np.sqrt(ac[t]) * eps - np.sqrt(1 - ac[t]) * x0
                h["eps_from_x0"] = (np.sqrt(1.0 / ac[t]) * xt - x0) / np.sqrt(1.0 / ac[t] - 1)
                v = eps  # any network output read as v
                x0_of_v = np.sqrt(ac[t]) * xt - np.sqrt(1 - ac[t]) * v
                h["eps_from_v"] = (np.sqrt(1.0 / ac[t]) * xt - x0_of_v) / np.sqrt(1.0 / ac[t] - 1)
                snr = ac[t] / (1 - ac[t])
                h["min_snr5"] = np.array([min(snr, 5) / snr, min(snr, 5), min(snr, 5) / (snr + 1)])
        lowpass(f)


def lowpass(f):
    """The structure filter in PyTorch: avg_pool2d by k, then nearest or
    bilinear (align_corners=False) interpolation back to R x R."""
    rng = np.random.default_rng(5)
    x = rng.normal(size=(3, 12, 12)).astype(np.float32)
    f["lowpass/x"] = x
    t = torch.from_numpy(x)[None]
    for k in (2, 3, 4):
        lo = F.avg_pool2d(t, k)
        f[f"lowpass/k{k}/box"] = F.interpolate(lo, scale_factor=k, mode="nearest")[0].numpy()
        f[f"lowpass/k{k}/bilinear"] = F.interpolate(lo, scale_factor=k, mode="bilinear", align_corners=False)[0].numpy()


if __name__ == "__main__":
    main()

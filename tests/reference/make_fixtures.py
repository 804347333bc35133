"""Writes tests/data/nn/ops.h5: small random cases of every NN-core kernel
computed by PyTorch (Debian's python3-torch), with all gradients.

Each case is a group holding its inputs, parameters, the forward output
`out`, a random upstream gradient `dout`, and the gradients PyTorch's
autograd gives for sum(out * dout): `d<name>` for every input and
parameter. Run with /usr/bin/python3 from the repository root; the output
is committed so that `make test` needs no PyTorch."""
import math
import os

import h5py
import torch
import torch.nn.functional as F

torch.manual_seed(1234)
OUT = os.path.join("tests", "data", "nn", "ops.h5")


def save(f, name, tensors, fn, extra=None):
    """tensors: dict of leaf tensors that get gradients; fn(**tensors) -> out."""
    g = f.create_group(name)
    leaves = {k: v.clone().requires_grad_(True) for k, v in tensors.items()}
    out = fn(**leaves)
    dout = torch.randn_like(out)
    (out * dout).sum().backward()
    for k, v in leaves.items():
        g[k] = v.detach().numpy()
        g["d" + k] = v.grad.numpy()
    g["out"] = out.detach().numpy()
    g["dout"] = dout.numpy()
    for k, v in (extra or {}).items():
        g[k] = v


def conv_case(f, name, B, C, H, W, O, k, stride, pad):
    save(f, name, {"x": torch.randn(B, C, H, W), "w": torch.randn(O, C, k, k) * 0.3, "b": torch.randn(O)},
         lambda x, w, b: F.conv2d(x, w, b, stride=stride, padding=pad),
         {"dims": torch.tensor([B, C, H, W, O, k, stride, pad], dtype=torch.int32).numpy()})


def timestep_embedding(t, dim, max_period=10000):
    # guided-diffusion's nn.timestep_embedding, in float64: in float32 the
    # rounding of t * freq alone moves cos(999 f) by ~3e-5, so the kernel
    # computes in double and is held to the exact function
    half = dim // 2
    freqs = torch.exp(-math.log(max_period) * torch.arange(start=0, end=half, dtype=torch.float64) / half)
    args = t[:, None].double() * freqs[None]
    emb = torch.cat([torch.cos(args), torch.sin(args)], dim=-1)
    if dim % 2:
        emb = torch.cat([emb, torch.zeros_like(emb[:, :1])], dim=-1)
    return emb


def qkv_attention_legacy(qkv, n_heads):
    # guided-diffusion's QKVAttentionLegacy
    bs, width, length = qkv.shape
    ch = width // (3 * n_heads)
    q, k, v = qkv.reshape(bs * n_heads, ch * 3, length).split(ch, dim=1)
    scale = 1 / math.sqrt(math.sqrt(ch))
    weight = torch.einsum("bct,bcs->bts", q * scale, k * scale)
    weight = torch.softmax(weight.float(), dim=-1).type(weight.dtype)
    a = torch.einsum("bts,bcs->bct", weight, v)
    return a.reshape(bs, -1, length)


with h5py.File(OUT, "w") as f:
    save(f, "linear", {"x": torch.randn(5, 7), "w": torch.randn(3, 7), "b": torch.randn(3)}, lambda x, w, b: F.linear(x, w, b))
    conv_case(f, "conv3_s1_p1", 2, 3, 6, 5, 4, 3, 1, 1)
    conv_case(f, "conv3_s2_p1", 2, 3, 7, 6, 4, 3, 2, 1)
    conv_case(f, "conv3_s1_p0", 1, 2, 5, 5, 3, 3, 1, 0)
    conv_case(f, "conv1_s1_p0", 2, 5, 4, 4, 3, 1, 1, 0)
    save(f, "groupnorm", {"x": torch.randn(2, 8, 3, 4) * 2 + 1, "gamma": torch.randn(8), "beta": torch.randn(8)},
         lambda x, gamma, beta: F.group_norm(x, 4, gamma, beta, eps=1e-5),
         {"dims": torch.tensor([2, 8, 12, 4], dtype=torch.int32).numpy()})
    save(f, "silu", {"x": torch.randn(64) * 3}, lambda x: F.silu(x))
    save(f, "relu", {"x": torch.randn(64)}, lambda x: F.relu(x))
    save(f, "upsample2x", {"x": torch.randn(2, 3, 3, 4)}, lambda x: F.interpolate(x, scale_factor=2, mode="nearest"))
    save(f, "avgpool2x", {"x": torch.randn(2, 3, 4, 6)}, lambda x: F.avg_pool2d(x, kernel_size=2, stride=2))
    g = f.create_group("timestep")
    t = torch.tensor([0.0, 1.0, 17.5, 999.0])
    g["t"] = t.numpy()
    g["out8"] = timestep_embedding(t, 8).numpy()
    g["out7"] = timestep_embedding(t, 7).numpy()
    g["out128"] = timestep_embedding(t, 128).numpy()
    save(f, "attention", {"qkv": torch.randn(2, 2 * 3 * 4, 6)}, lambda qkv: qkv_attention_legacy(qkv, 2),
         {"dims": torch.tensor([2, 2, 4, 6], dtype=torch.int32).numpy()})
    # losses: out is the scalar mean loss, dout 1
    g = f.create_group("mse")
    p, y = torch.randn(20, requires_grad=True), torch.randn(20)
    l = F.mse_loss(p, y); l.backward()
    g["pred"], g["target"], g["loss"], g["dpred"] = p.detach().numpy(), y.numpy(), l.detach().reshape(1).numpy(), p.grad.numpy()
    g = f.create_group("bce")
    p, y = (torch.randn(20) * 4).requires_grad_(True), torch.rand(20)
    l = F.binary_cross_entropy_with_logits(p, y); l.backward()
    g["pred"], g["target"], g["loss"], g["dpred"] = p.detach().numpy(), y.numpy(), l.detach().reshape(1).numpy(), p.grad.numpy()
    g = f.create_group("cross_entropy")
    p, y = torch.randn(6, 3, requires_grad=True), torch.randint(0, 3, (6,))
    l = F.cross_entropy(p, y); l.backward()
    g["pred"], g["labels"], g["loss"], g["dpred"] = p.detach().numpy(), y.int().numpy(), l.detach().reshape(1).numpy(), p.grad.numpy()
    # triplane sampling: points inside, on and outside the cube [-0.55, 0.55]^3
    C, R, N = 3, 5, 40
    pts = torch.rand(N, 3) * 1.3 - 0.65
    pts[0] = torch.tensor([0.55, -0.55, 0.55])
    pts[1] = torch.tensor([0.0, 0.0, 0.0])

    def sample(planes):
        axes = [(0, 1), (0, 2), (1, 2)]  # xy, xz, yz; plane uv: row u, column v
        feat = 0
        for k, (a, b) in enumerate(axes):
            grid = torch.stack([pts[:, b], pts[:, a]], dim=-1) / 0.55  # grid_sample: x = column, y = row
            s = F.grid_sample(planes[k][None], grid.view(1, 1, N, 2), mode="bilinear", padding_mode="zeros", align_corners=True)
            feat = feat + s[0, :, 0, :].t()
        return feat
    save(f, "triplane_sample", {"planes": torch.randn(3, C, R, R)}, sample,
         {"points": pts.numpy(), "dims": torch.tensor([C, R, N], dtype=torch.int32).numpy()})

    def crossplane(x):
        xy, xz, yz = x[:, 0], x[:, 1], x[:, 2]
        R = x.shape[-1]
        rows = lambda m: m[..., :, None].expand(*m.shape, R)   # m indexed by the plane's row axis
        cols = lambda m: m[..., None, :].expand(*m.shape[:-1], R, m.shape[-1])  # by its column axis
        p_xy = torch.cat([xy, rows(xz.mean(-1)), cols(yz.mean(-1))], dim=1)   # x from xz, y from yz
        p_xz = torch.cat([xz, rows(xy.mean(-1)), cols(yz.mean(-2))], dim=1)   # x from xy, z from yz
        p_yz = torch.cat([yz, rows(xy.mean(-2)), cols(xz.mean(-2))], dim=1)   # y from xy, z from xz
        return torch.stack([p_xy, p_xz, p_yz], dim=1)
    save(f, "crossplane", {"x": torch.randn(2, 3, 2, 4, 4)}, crossplane,
         {"dims": torch.tensor([2, 2, 4], dtype=torch.int32).numpy()})

    basis = torch.randn(3, 5)
    save(f, "fourier", {"x": torch.randn(7, 3) * 0.3},
         lambda x: torch.cat([torch.sin(2 * math.pi * x @ basis), torch.cos(2 * math.pi * x @ basis)], dim=-1),
         {"basis": basis.numpy(), "dims": torch.tensor([7, 3, 5], dtype=torch.int32).numpy()})
    save(f, "maxpool_points", {"x": torch.randn(2, 4, 9)}, lambda x: x.max(dim=2).values,
         {"dims": torch.tensor([2, 4, 9], dtype=torch.int32).numpy()})
    # optimizers: 5 steps from the same start and gradients
    for name, make in [("adam", lambda ps: torch.optim.Adam(ps, lr=1e-2, weight_decay=0.1)),
                       ("adamw", lambda ps: torch.optim.AdamW(ps, lr=1e-2, weight_decay=0.1))]:
        g = f.create_group(name)
        p0 = torch.randn(17)
        grads = torch.randn(5, 17)
        p = p0.clone().requires_grad_(True)
        opt = make([p])
        for k in range(5):
            p.grad = grads[k].clone()
            opt.step()
        g["p0"], g["grads"], g["p5"] = p0.numpy(), grads.numpy(), p.detach().numpy()
    g = f.create_group("clip")
    grad = torch.randn(30) * 3
    p = torch.zeros(30, requires_grad=True)
    p.grad = grad.clone()
    norm = torch.nn.utils.clip_grad_norm_([p], 1.5)
    g["g"], g["clipped"], g["norm"] = grad.numpy(), p.grad.numpy(), norm.reshape(1).numpy()
print("wrote", OUT)

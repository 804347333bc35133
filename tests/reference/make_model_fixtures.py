"""Writes tests/data/nn/models.h5: whole models built in PyTorch with the
structure and state_dict names of guided-diffusion's UNetModel, random
weights, an input, the output, a random upstream gradient, and the
gradients of sum(out * dout) for the input and every parameter.

Written from the guided-diffusion model description (ResBlock with
GroupNorm(32)/SiLU and scale-shift timestep conditioning, legacy-order
QKV attention, resblock up/down, zero-initialised output conv), with the
cross-plane convolution of DESIGN §3 in place of every 3x3 conv when
cross=True. Run with /usr/bin/python3 from the repository root."""
import math
import os

import sys

import h5py
import torch
import torch.nn as nn
import torch.nn.functional as F

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from gd_models import EncoderUNet, UNet  # noqa: E402

torch.manual_seed(4321)
OUT = os.path.join("tests", "data", "nn", "models.h5")


def unet_case(f, name, B, C, R, cross, **kw):
    cin = C if cross else 3 * C
    model = EncoderUNet(cin, 2, **kw, cross=cross, image_size=R) if name.startswith("classifier") else UNet(cin, cin, **kw, cross=cross)
    with torch.no_grad():
        for pname, p in model.named_parameters():
            p.copy_(torch.randn_like(p) * 0.15)
            if ".norm" in pname or "layers.0." in pname or pname.startswith("out.0"):
                p.add_(1.0 if pname.endswith("weight") else 0.0)
            # exactly representable in float16, so the weights are stored at half the size and lose nothing
            p.copy_(p.half().float())
    x = torch.randn(B * (3 if cross else 1), cin, R, R, requires_grad=True)
    t = torch.tensor([3.0, 611.0][:B])
    out = model(x, t)
    dout = torch.randn_like(out)
    (out * dout).sum().backward()
    g = f.create_group(name)
    z = dict(compression="gzip", shuffle=True)
    for pname, p in model.named_parameters():
        g.create_dataset("params/" + pname, data=p.detach().half().numpy(), **z)
        g.create_dataset("grads/" + pname, data=p.grad.numpy(), **z)
    g["x"], g["t"], g["out"], g["dout"], g["dx"] = x.detach().numpy(), t.numpy(), out.detach().numpy(), dout.numpy(), x.grad.numpy()
    g["nparams"] = torch.tensor([sum(p.numel() for p in model.parameters())]).numpy()


with h5py.File(OUT, "w") as f:
    # with 32 channels GroupNorm(32) has one channel per group and cancels
    # any per-channel constant (conv biases before it, the timestep added
    # without scale-shift), so the concat case widens its second level to 64
    common = dict(mc=32, nres=1, attn_ds=(2,), head_ch=16)
    unet_case(f, "unet_cross", 2, 4, 8, True, ss=True, updown=True, mult=(1, 1), **common)
    unet_case(f, "unet_concat", 2, 4, 8, False, ss=False, updown=False, mult=(1, 2), **common)
    unet_case(f, "classifier_cross", 2, 4, 8, True, ss=True, updown=True, mult=(1, 1), **common)
    # PointNet (small widths; the structure of the default 64-128-1024 / 512-256)
    class PointNet(nn.Module):
        def __init__(self, mlp, fc, k):
            super().__init__()
            self.mlp1, self.mlp2, self.mlp3 = nn.Linear(3, mlp[0]), nn.Linear(mlp[0], mlp[1]), nn.Linear(mlp[1], mlp[2])
            self.fc1, self.fc2, self.fc3 = nn.Linear(mlp[2], fc[0]), nn.Linear(fc[0], fc[1]), nn.Linear(fc[1], k)

        def forward(self, x):  # [B, N, 3]
            h = self.mlp3(F.relu(self.mlp2(F.relu(self.mlp1(x)))))
            g = h.max(dim=1).values
            return self.fc3(F.relu(self.fc2(F.relu(self.fc1(g)))))

    def save_model(name, model, inputs, fn, extra):
        leaves = {k: v.clone().requires_grad_(True) for k, v in inputs.items()}
        out = fn(model, **leaves)
        dout = torch.randn_like(out)
        (out * dout).sum().backward()
        g = f.create_group(name)
        for pname, p in model.named_parameters():
            g["params/" + pname] = p.detach().numpy()
            if p.grad is not None:
                g["grads/" + pname] = p.grad.numpy()
        for k, v in leaves.items():
            g[k] = v.detach().numpy()
            g["d" + k] = v.grad.numpy()
        g["out"], g["dout"] = out.detach().numpy(), dout.numpy()
        for k, v in extra.items():
            g[k] = v

    pn = PointNet((16, 32, 64), (32, 16), 5)
    save_model("pointnet", pn, {"pts": torch.randn(3, 50, 3) * 0.3}, lambda m, pts: m(pts),
               {"dims": torch.tensor([16, 32, 64, 32, 16, 5, 3, 50], dtype=torch.int32).numpy()})

    # occupancy decoder: triplane feature -> Fourier -> 3 x (FC 128, ReLU) -> 1
    C, R, M, H, N = 4, 8, 16, 128, 60

    class Decoder(nn.Module):
        def __init__(self):
            super().__init__()
            self.basis = torch.randn(C, M)
            self.fc1, self.fc2, self.fc3, self.out = nn.Linear(2 * M, H), nn.Linear(H, H), nn.Linear(H, H), nn.Linear(H, 1)

    dec = Decoder()
    pts = torch.rand(N, 3) * 1.1 - 0.55

    def decode(m, planes):
        axes = [(0, 1), (0, 2), (1, 2)]
        feat = 0
        for k, (a, b) in enumerate(axes):
            grid = torch.stack([pts[:, b], pts[:, a]], dim=-1) / 0.55
            feat = feat + F.grid_sample(planes[k][None], grid.view(1, 1, N, 2), mode="bilinear", padding_mode="zeros", align_corners=True)[0, :, 0, :].t()
        z = 2 * math.pi * feat @ m.basis
        h = torch.cat([torch.sin(z), torch.cos(z)], dim=-1)
        h = F.relu(m.fc3(F.relu(m.fc2(F.relu(m.fc1(h))))))
        return m.out(h)[:, 0]
    save_model("decoder", dec, {"planes": torch.randn(3, C, R, R) * 0.1}, decode,
               {"points": pts.numpy(), "params/fourier.basis": dec.basis.numpy(), "dims": torch.tensor([C, R, M, H, N], dtype=torch.int32).numpy()})
print("wrote", OUT)

"""PyTorch models with guided-diffusion's structure and state_dict names
(UNetModel, EncoderUNetModel with attention pooling) and the cross-plane
convolution of DESIGN §3: the reference for the NN core's fixtures and the
peer of its benchmarks."""
import math

import torch
import torch.nn as nn
import torch.nn.functional as F


def crossplane(x):
    # x: [3B, C, R, R] planes xy, xz, yz per triplane -> [3B, 3C, R, R]
    n, c, r, _ = x.shape
    t = x.view(n // 3, 3, c, r, r)
    xy, xz, yz = t[:, 0], t[:, 1], t[:, 2]
    rows = lambda m: m[..., :, None].expand(*m.shape, r)
    cols = lambda m: m[..., None, :].expand(*m.shape[:-1], r, m.shape[-1])
    p_xy = torch.cat([xy, rows(xz.mean(-1)), cols(yz.mean(-1))], dim=1)
    p_xz = torch.cat([xz, rows(xy.mean(-1)), cols(yz.mean(-2))], dim=1)
    p_yz = torch.cat([yz, rows(xy.mean(-2)), cols(xz.mean(-2))], dim=1)
    return torch.stack([p_xy, p_xz, p_yz], dim=1).reshape(n, 3 * c, r, r)


class CrossConv(nn.Conv2d):
    """A 3x3 conv whose input is the cross-plane aggregate (3x the channels)."""
    def __init__(self, cin, cout, stride=1):
        super().__init__(3 * cin, cout, 3, stride=stride, padding=1)

    def forward(self, x):
        return super().forward(crossplane(x))


def conv3(cin, cout, cross, stride=1):
    return CrossConv(cin, cout, stride) if cross else nn.Conv2d(cin, cout, 3, stride=stride, padding=1)


def norm(c):
    return nn.GroupNorm(32, c, eps=1e-5)


def timestep_embedding(t, dim, max_period=10000):
    half = dim // 2
    freqs = torch.exp(-math.log(max_period) * torch.arange(half, dtype=torch.float64) / half)
    args = t[:, None].double() * freqs[None]
    return torch.cat([torch.cos(args), torch.sin(args)], dim=-1).float()


class Up(nn.Module):
    def __init__(self, c, use_conv, cross):
        super().__init__()
        self.use_conv = use_conv
        if use_conv:
            self.conv = conv3(c, c, cross)

    def forward(self, x):
        x = F.interpolate(x, scale_factor=2, mode="nearest")
        return self.conv(x) if self.use_conv else x


class Down(nn.Module):
    def __init__(self, c, use_conv, cross):
        super().__init__()
        self.use_conv = use_conv
        if use_conv:
            self.op = conv3(c, c, cross, stride=2)

    def forward(self, x):
        return self.op(x) if self.use_conv else F.avg_pool2d(x, 2)


class ResBlock(nn.Module):
    def __init__(self, cin, emb, cout, ss, cross, planes, up=False, down=False):
        super().__init__()
        self.ss, self.planes = ss, planes
        self.in_layers = nn.Sequential(norm(cin), nn.SiLU(), conv3(cin, cout, cross))
        self.updown = up or down
        if up:
            self.h_upd, self.x_upd = Up(cin, False, cross), Up(cin, False, cross)
        elif down:
            self.h_upd, self.x_upd = Down(cin, False, cross), Down(cin, False, cross)
        self.emb_layers = nn.Sequential(nn.SiLU(), nn.Linear(emb, 2 * cout if ss else cout))
        self.out_layers = nn.Sequential(norm(cout), nn.SiLU(), nn.Dropout(0.0), conv3(cout, cout, cross))
        self.skip_connection = nn.Identity() if cin == cout else nn.Conv2d(cin, cout, 1)

    def forward(self, x, emb):
        if self.updown:
            h = self.in_layers[:-1](x)
            h, x = self.h_upd(h), self.x_upd(x)
            h = self.in_layers[-1](h)
        else:
            h = self.in_layers(x)
        e = self.emb_layers(emb).repeat_interleave(self.planes, dim=0)[..., None, None]
        if self.ss:
            scale, shift = torch.chunk(e, 2, dim=1)
            h = self.out_layers[0](h) * (1 + scale) + shift
            h = self.out_layers[1:](h)
        else:
            h = self.out_layers(h + e)
        return self.skip_connection(x) + h


class Attention(nn.Module):
    def __init__(self, c, heads):
        super().__init__()
        self.heads = heads
        self.norm = norm(c)
        self.qkv = nn.Conv1d(c, 3 * c, 1)
        self.proj_out = nn.Conv1d(c, c, 1)

    def forward(self, x):
        b, c, hh, ww = x.shape
        x = x.reshape(b, c, -1)
        qkv = self.qkv(self.norm(x))
        bs, width, length = qkv.shape
        ch = width // (3 * self.heads)
        q, k, v = qkv.reshape(bs * self.heads, 3 * ch, length).split(ch, dim=1)
        s = 1 / math.sqrt(math.sqrt(ch))
        w = torch.softmax(torch.einsum("bct,bcs->bts", q * s, k * s), dim=-1)
        a = torch.einsum("bts,bcs->bct", w, v).reshape(bs, -1, length)
        return (x + self.proj_out(a)).reshape(b, c, hh, ww)


class Seq(nn.ModuleList):
    def forward(self, x, emb):
        for m in self:
            x = m(x, emb) if isinstance(m, ResBlock) else m(x)
        return x


class UNet(nn.Module):
    def __init__(self, cin, cout, mc, mult, nres, attn_ds, head_ch, ss, updown, cross):
        super().__init__()
        planes = 3 if cross else 1
        E = 4 * mc
        self.mc, self.planes = mc, planes
        self.time_embed = nn.Sequential(nn.Linear(mc, E), nn.SiLU(), nn.Linear(E, E))
        ch = mult[0] * mc
        self.input_blocks = nn.ModuleList([Seq([conv3(cin, ch, cross)])])
        chans, ds = [ch], 1
        for level, m in enumerate(mult):
            for _ in range(nres):
                layers = [ResBlock(ch, E, m * mc, ss, cross, planes)]
                ch = m * mc
                if ds in attn_ds:
                    layers.append(Attention(ch, ch // head_ch))
                self.input_blocks.append(Seq(layers))
                chans.append(ch)
            if level != len(mult) - 1:
                self.input_blocks.append(Seq([ResBlock(ch, E, ch, ss, cross, planes, down=True) if updown else Down(ch, True, cross)]))
                chans.append(ch)
                ds *= 2
        self.middle_block = Seq([ResBlock(ch, E, ch, ss, cross, planes), Attention(ch, ch // head_ch), ResBlock(ch, E, ch, ss, cross, planes)])
        self.output_blocks = nn.ModuleList()
        for level, m in list(enumerate(mult))[::-1]:
            for i in range(nres + 1):
                ich = chans.pop()
                layers = [ResBlock(ch + ich, E, m * mc, ss, cross, planes)]
                ch = m * mc
                if ds in attn_ds:
                    layers.append(Attention(ch, ch // head_ch))
                if level and i == nres:
                    layers.append(ResBlock(ch, E, ch, ss, cross, planes, up=True) if updown else Up(ch, True, cross))
                    ds //= 2
                self.output_blocks.append(Seq(layers))
        self.out = nn.Sequential(norm(ch), nn.SiLU(), conv3(mult[0] * mc, cout, cross))

    def forward(self, x, t):
        emb = self.time_embed(timestep_embedding(t, self.mc))
        hs, h = [], x
        for m in self.input_blocks:
            h = m(h, emb)
            hs.append(h)
        h = self.middle_block(h, emb)
        for m in self.output_blocks:
            h = m(torch.cat([h, hs.pop()], dim=1), emb)
        return self.out(h)


class AttentionPool(nn.Module):
    """guided-diffusion's AttentionPool2d with the new-order QKVAttention;
    in cross-plane mode the tokens of a triplane's three planes are pooled
    together (mean token first, then plane after plane)."""
    def __init__(self, spatial, c, head_ch, out, planes):
        super().__init__()
        self.planes, self.heads = planes, c // head_ch
        self.positional_embedding = nn.Parameter(torch.randn(c, planes * spatial ** 2 + 1) / c ** 0.5)
        self.qkv_proj = nn.Conv1d(c, 3 * c, 1)
        self.c_proj = nn.Conv1d(c, out, 1)

    def forward(self, x):
        n, c, hh, ww = x.shape
        b = n // self.planes
        x = x.reshape(b, self.planes, c, hh * ww).permute(0, 2, 1, 3).reshape(b, c, -1)
        x = torch.cat([x.mean(dim=-1, keepdim=True), x], dim=-1) + self.positional_embedding[None]
        qkv = self.qkv_proj(x)
        bs, width, length = qkv.shape
        ch = width // (3 * self.heads)
        q, k, v = qkv.chunk(3, dim=1)
        s = 1 / math.sqrt(math.sqrt(ch))
        w = torch.einsum("bct,bcs->bts", (q * s).reshape(bs * self.heads, ch, length), (k * s).reshape(bs * self.heads, ch, length))
        w = torch.softmax(w, dim=-1)
        a = torch.einsum("bts,bcs->bct", w, v.reshape(bs * self.heads, ch, length)).reshape(bs, -1, length)
        return self.c_proj(a)[:, :, 0]


class EncoderUNet(UNet):
    """EncoderUNetModel(pool="attention"): the UNet's encoder half."""
    def __init__(self, cin, cout, mc, mult, nres, attn_ds, head_ch, ss, updown, cross, image_size):
        super().__init__(cin, cout, mc, mult, nres, attn_ds, head_ch, ss, updown, cross)
        del self.output_blocks
        ch, ds = mult[-1] * mc, 2 ** (len(mult) - 1)
        self.out = nn.Sequential(norm(ch), nn.SiLU(), AttentionPool(image_size // ds, ch, head_ch, cout, 3 if cross else 1))

    def forward(self, x, t):
        emb = self.time_embed(timestep_embedding(t, self.mc))
        h = x
        for m in self.input_blocks:
            h = m(h, emb)
        return self.out(self.middle_block(h, emb))


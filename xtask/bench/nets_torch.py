#!/usr/bin/env python3
"""PyTorch mirror of read-nets' reverse network (and motion VAE), for benchmarking only.

Benchmark-only: never imported by tests or CI. `cargo xtask bench nets` writes the
read-nets configs as JSON and runs this script with the same shapes, so that candle and
PyTorch are timed on the same machine in one run.

Usage: nets_torch.py --reverse-config R.json --vae-config V.json --threads N
                     --train-batch 32 --warmup 2 --iters 10
Prints one JSON object with median seconds per operation.
"""
import argparse
import json
import math
import statistics
import time

import torch
import torch.nn as nn
import torch.nn.functional as F


class Bottleneck(nn.Module):
    def __init__(self, dim, scale):
        super().__init__()
        inner = dim // 4
        self.reduce = nn.Conv2d(dim, inner, 1)
        self.norm1 = nn.GroupNorm(1, inner)
        self.conv = nn.Conv2d(inner, inner, 3, padding=1)
        self.norm2 = nn.GroupNorm(1, inner)
        self.expand = nn.Conv2d(inner, dim, 1)
        self.gamma = nn.Parameter(torch.full((dim, 1, 1), scale))

    def forward(self, x):
        h = F.gelu(self.norm1(self.reduce(x)))
        h = F.gelu(self.norm2(self.conv(h)))
        return x + self.gamma * self.expand(h)


class ImageEncoder(nn.Module):
    def __init__(self, cfg):
        super().__init__()
        dims, scale = cfg["dims"], cfg["layer_scale_init"]
        self.stem = nn.Conv2d(cfg["in_channels"], dims[0], 3, padding=1)
        self.stages = nn.ModuleList()
        for i, (dim, depth) in enumerate(zip(dims, cfg["encoder_depths"])):
            if i == 0:
                down = nn.Sequential(nn.Conv2d(dim, dim, 4, stride=4), nn.GroupNorm(1, dim))
            else:
                down = nn.Sequential(nn.GroupNorm(1, dims[i - 1]), nn.Conv2d(dims[i - 1], dim, 2, stride=2))
            self.stages.append(nn.Sequential(down, *[Bottleneck(dim, scale) for _ in range(depth)]))
        self.ups = nn.ModuleList()
        self.fuses = nn.ModuleList()
        self.dec = nn.ModuleList()
        for i, depth in enumerate(cfg["decoder_depths"]):
            deep = dims[i + 1]
            self.ups.append(nn.Sequential(nn.GroupNorm(1, deep), nn.ConvTranspose2d(deep, deep // 2, 2, stride=2)))
            self.fuses.append(nn.Conv2d(deep // 2 + dims[i], dims[i], 1))
            self.dec.append(nn.Sequential(*[Bottleneck(dims[i], scale) for _ in range(depth)]))
        self.last = nn.ConvTranspose2d(dims[0], cfg["out_channels"], 4, stride=4)

    def forward(self, x):  # x: B, 4, H, W
        x = F.gelu(self.stem(x))
        skips = []
        for stage in self.stages:
            x = stage(x)
            skips.append(x)
        feature = skips.pop()
        for i in reversed(range(len(self.ups))):
            up = self.ups[i](feature)
            feature = self.dec[i](self.fuses[i](torch.cat([up, skips[i]], 1)))
        return self.last(feature)


def sample_bilinear(features, uv):
    """features B, C, H, W; uv B, S, 2 -> B, S, C (align-corners, border)."""
    grid = uv.detach().unsqueeze(1)  # B, 1, S, 2
    out = F.grid_sample(features, grid, mode="bilinear", padding_mode="border", align_corners=True)
    return out.squeeze(2).transpose(1, 2)


def positional(length, dim):
    pe = torch.zeros(length, dim)
    pos = torch.arange(length, dtype=torch.float).unsqueeze(1)
    div = torch.exp(torch.arange(0, dim, 2).float() * (-math.log(10000.0) / dim))
    pe[:, 0::2] = torch.sin(pos * div)
    pe[:, 1::2] = torch.cos(pos * div)
    return pe


def mlp(widths):
    layers = []
    for i in range(len(widths) - 1):
        layers.append(nn.Linear(widths[i], widths[i + 1]))
        if i + 2 < len(widths):
            layers.append(nn.GELU())
    return nn.Sequential(*layers)


KEYS = [2, 1, 6, 1]  # uv, z, rot, grip


class ReverseNet(nn.Module):
    def __init__(self, cfg):
        super().__init__()
        t = cfg["transformer"]
        d = t["d_model"]
        self.s, self.d, self.scale = cfg["horizon"], d, cfg["time_scale"]
        self.image_encoder = ImageEncoder(cfg["image"])
        self.pose_embed = mlp([10, d, 2 * d, d])
        self.time_embed = mlp([d, d, 2 * d, d])
        layer = nn.TransformerEncoderLayer(d, t["heads"], t["ff_dim"], dropout=0.0, activation="gelu", batch_first=True)
        self.transformer = nn.TransformerEncoder(layer, t["layers"], enable_nested_tensor=False)
        h = cfg["head_hidden"]
        self.heads = nn.ModuleList([mlp([d, h, h, k]) for k in KEYS])
        self.register_buffer("pe", positional(self.s + 1, d))

    def time_features(self, t):
        half = self.d // 2
        step = math.log(5000) / (half - 1)
        freqs = torch.exp(torch.arange(half) * -step)
        ang = (t * self.scale)[:, None] * freqs[None]
        return torch.cat([ang.sin(), ang.cos()], -1)

    def forward(self, images, poses, t):
        feats = self.image_encoder(images)
        s = self.s
        img_tok = sample_bilinear(feats, poses[..., :2]) + self.pe[:s]
        pose_tok = self.pose_embed(poses) + self.pe[:s]
        time_tok = self.time_embed(self.time_features(t)).unsqueeze(1) + self.pe[s:s + 1]
        out = self.transformer(torch.cat([pose_tok, time_tok, img_tok], 1))[:, :s]
        return poses + torch.cat([h(out) for h in self.heads], -1)


class MotionVae(nn.Module):
    def __init__(self, cfg):
        super().__init__()
        d, s = cfg["latent_dim"], cfg["horizon"]
        self.s, self.d = s, d
        self.pose_embed = mlp([10, d, 2 * d, d])
        self.mu_token = nn.Parameter(torch.randn(d))
        self.sigma_token = nn.Parameter(torch.randn(d))
        enc = nn.TransformerEncoderLayer(d, cfg["heads"], cfg["ff_dim"], dropout=0.0, activation="gelu", batch_first=True)
        self.encoder = nn.TransformerEncoder(enc, cfg["layers"], enable_nested_tensor=False)
        dec = nn.TransformerDecoderLayer(d, cfg["heads"], cfg["ff_dim"], dropout=0.0, activation="gelu", batch_first=True)
        self.decoder = nn.TransformerDecoder(dec, cfg["layers"])
        self.latent_bias = nn.Parameter(torch.randn(d))
        h = cfg["head_hidden"]
        self.heads = nn.ModuleList([nn.Sequential(nn.Linear(d, h), nn.PReLU(), nn.Linear(h, k)) for k in KEYS])
        self.register_buffer("pe", positional(s + 2, d))
        self.kl_weight, self.uv_weight = cfg["kl_weight"], cfg["uv_weight"]

    def loss(self, motions, noise):
        b = motions.shape[0]
        tok = torch.stack([self.mu_token, self.sigma_token]).expand(b, 2, self.d)
        out = self.encoder(torch.cat([tok, self.pose_embed(motions)], 1) + self.pe[: self.s + 2])
        mu, logvar = out[:, 0], out[:, 1]
        z = mu + torch.exp(0.5 * logvar) * noise
        q = self.pe[: self.s].expand(b, self.s, self.d)
        dec = self.decoder(q, (z + self.latent_bias).unsqueeze(1))
        recon = torch.cat([h(dec) for h in self.heads], -1)
        loss = 0
        start = 0
        for i, k in enumerate(KEYS):
            term = F.mse_loss(recon[..., start:start + k], motions[..., start:start + k])
            loss = loss + (self.uv_weight if i == 0 else 1.0) * term
            start += k
        kl = (0.5 * (logvar.exp() + mu ** 2 - 1 - logvar)).sum(-1).mean()
        return loss + self.kl_weight * kl


def median_time(fn, warmup, iters):
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(iters):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--reverse-config", required=True)
    ap.add_argument("--vae-config", required=True)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--train-batch", type=int, default=32)
    ap.add_argument("--warmup", type=int, default=2)
    ap.add_argument("--iters", type=int, default=10)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    rcfg = json.load(open(args.reverse_config))
    vcfg = json.load(open(args.vae_config))
    h, w = rcfg["image"]["image_size"]
    s = rcfg["horizon"]

    net = ReverseNet(rcfg)
    opt = torch.optim.AdamW(net.parameters(), lr=1e-4, weight_decay=0.0)
    b = args.train_batch
    images = torch.rand(b, 4, h, w)
    poses = torch.rand(b, s, 10) * 1.8 - 0.9
    target = torch.rand(b, s, 10) * 1.8 - 0.9
    t = torch.rand(b)

    def train_step():
        opt.zero_grad(set_to_none=True)
        loss = F.mse_loss(net(images, poses, t), target)
        loss.backward()
        opt.step()

    def infer():
        with torch.inference_mode():
            net(images[:1], poses[:1], t[:1])

    vae = MotionVae(vcfg)
    vopt = torch.optim.AdamW(vae.parameters(), lr=1e-4, weight_decay=0.0)
    noise = torch.randn(b, vcfg["latent_dim"])

    def vae_step():
        vopt.zero_grad(set_to_none=True)
        vae.loss(poses, noise).backward()
        vopt.step()

    train_s = median_time(train_step, args.warmup, args.iters)
    # Inference as a user would run it: eval mode (PyTorch's fused transformer fast path)
    # and no autograd.
    net.eval()
    infer_s = median_time(infer, args.warmup, args.iters * 3)
    result = {
        "torch_version": torch.__version__,
        "threads": args.threads,
        "reverse_params": sum(p.numel() for p in net.parameters()),
        "vae_params": sum(p.numel() for p in vae.parameters()),
        "reverse_train_step_s": train_s,
        "reverse_forward_b1_s": infer_s,
        "vae_train_step_s": median_time(vae_step, args.warmup, args.iters),
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main()

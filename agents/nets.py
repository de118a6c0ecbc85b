"""Networks for H2RL on the packing grid: an actor with policy + feasibility heads, and a critic.

Both read the grid env's observation: ``heightmap`` int64 [..., W, L] and ``box`` int64 [..., 3],
any number of leading dims (flattened inside and restored, so GAE can run with ``deactivate_vmap``).

The actor is fully convolutional (a small two-level U-Net): per cell it emits 2 policy logits
(r = 0, 1) and 2 feasibility logits, flattened to the env's action index ``a = r*W*L + x*L + y``.
The critic is a strided CNN + MLP giving V(s); the teacher, the student and buffer control share it.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


FEATURES = ("base", "placement")
N_BASE, N_PLACEMENT = 7, 8


def planes(heightmap: torch.Tensor, box: torch.Tensor, bin_size: tuple[int, int, int], features: str = "base") -> torch.Tensor:
    """Observation -> float input planes [N, C, W, L].

    base (7): height, box w/l/d, headroom after the box, x, y (all / the bin's size).
    placement (+8): for each orientation r, per corner cell: resting height z / H, headroom H - z - d over H,
    support (footprint cells at z / footprint area) and whether the footprint lies inside the bin, from the
    grid's own footprint statistics (`agents.grid.footprint_stats`): what the arriving box would do there.
    """
    W, L, H = bin_size
    h = heightmap.float() / H
    n = h.shape[0]
    b = box.float() / torch.tensor([W, L, H], dtype=torch.float32, device=box.device)
    bw, bl, bd = (b[:, i].view(n, 1, 1).expand(n, W, L) for i in range(3))
    xs = torch.linspace(0, 1, W, device=h.device).view(1, W, 1).expand(n, W, L)
    ys = torch.linspace(0, 1, L, device=h.device).view(1, 1, L).expand(n, W, L)
    out = [h, bw, bl, bd, 1.0 - h - bd, xs, ys]
    if features == "placement":
        from agents.grid import footprint_stats

        with torch.no_grad():
            st = footprint_stats(heightmap, box)
            inside = st.inside.float()  # [N, 2, W, L]
            z = torch.where(st.inside, st.z.float(), float(H)) / H
            head = torch.where(st.inside, (H - st.z.float() - box[:, 2].float().view(n, 1, 1, 1)) / H, -1.0)
            area = box[:, :2].prod(1).float().clamp_min(1).view(n, 1, 1, 1)
            sup = torch.where(st.inside, st.count.float() / area, 0.0)
        out += [z[:, 0], z[:, 1], head[:, 0], head[:, 1], sup[:, 0], sup[:, 1], inside[:, 0], inside[:, 1]]
    elif features != "base":
        raise ValueError(f"features {features!r}: use one of {', '.join(FEATURES)}")
    return torch.stack(out, 1)


def n_planes(features: str) -> int:
    return N_BASE + (N_PLACEMENT if features == "placement" else 0)


class _Flat(nn.Module):
    """Flatten leading dims of (heightmap, box) and restore them on the outputs."""

    def __init__(self, bin_size, channels_last: bool = False, bf16: bool = False, features: str = "base"):
        super().__init__()
        if features not in FEATURES:
            raise ValueError(f"features {features!r}: use one of {', '.join(FEATURES)}")
        self.bin_size = tuple(int(v) for v in bin_size)
        self.features = features
        self.channels_last = channels_last
        self.bf16 = bf16

    def _inputs(self, heightmap, box):
        W, L, _ = self.bin_size
        if heightmap.shape[-2:] != (W, L):
            raise ValueError(f"heightmap is {tuple(heightmap.shape[-2:])}, this net was built for a {W}x{L} bin")
        lead = heightmap.shape[:-2]
        x = planes(heightmap.reshape(-1, W, L), box.reshape(-1, 3), self.bin_size, self.features)
        if self.channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        return x, lead

    def _autocast(self, x):
        return torch.autocast(x.device.type, dtype=torch.bfloat16, enabled=self.bf16)


ARCHS = ("unet", "lite")


class ActorNet(_Flat):
    """(heightmap, box) -> (policy logits [..., 2*W*L], feasibility logits [..., 2*W*L]).

    arch "unet": stem (c/2) at full resolution, two stride-2 levels (c), concatenated skips, a full-resolution
    1x1 merge (c). arch "lite": the same levels and receptive field with additive skips, the merge done at half
    resolution (c -> c/2) before the upsampling, so only c/2-channel maps exist at full resolution; about half the
    multiply-adds and memory traffic of "unet".
    """

    def __init__(self, bin_size, width: int = 32, channels_last: bool = False, bf16: bool = False, features: str = "base",
                 arch: str = "unet"):
        super().__init__(bin_size, channels_last, bf16, features)
        if arch not in ARCHS:
            raise ValueError(f"arch {arch!r}: use one of {', '.join(ARCHS)}")
        c1, c2 = width // 2, width
        self.width, self.arch = width, arch
        self.stem = nn.Conv2d(n_planes(features), c1, 3, padding=1)
        self.down1 = nn.Conv2d(c1, c2, 3, stride=2, padding=1)
        self.down2 = nn.Conv2d(c2, c2, 3, stride=2, padding=1)
        self.mid = nn.Conv2d(c2, c2, 3, padding=1)
        if arch == "unet":
            self.up1 = nn.Conv2d(2 * c2, c2, 3, padding=1)
            self.up2 = nn.Conv2d(c2 + c1, c2, 1)
            self.head = nn.Conv2d(c2, 4, 1)  # channels: policy r=0, r=1, feasibility r=0, r=1
        else:
            self.up1 = nn.Conv2d(c2, c2, 3, padding=1)
            self.up2 = nn.Conv2d(c2, c1, 1)
            self.head = nn.Conv2d(c1, 4, 1)
        if channels_last:
            self.to(memory_format=torch.channels_last)

    def forward(self, heightmap: torch.Tensor, box: torch.Tensor):
        x, lead = self._inputs(heightmap, box)
        with self._autocast(x):
            s = F.relu(self.stem(x))
            d1 = F.relu(self.down1(s))
            d2 = F.relu(self.mid(F.relu(self.down2(d1))))
            u1 = F.interpolate(d2, size=d1.shape[-2:], mode="nearest")
            if self.arch == "unet":
                u1 = F.relu(self.up1(torch.cat([u1, d1], 1)))
                u2 = F.interpolate(u1, size=s.shape[-2:], mode="nearest")
                u2 = F.relu(self.up2(torch.cat([u2, s], 1)))
            else:
                u1 = F.relu(self.up1(u1 + d1))
                u2 = F.relu(F.interpolate(self.up2(u1), size=s.shape[-2:], mode="nearest") + s)
        out = self.head(u2.float()).contiguous()  # fp32 head: [N, 4, W, L]
        logits = out[:, :2].reshape(*lead, -1)
        feas = out[:, 2:].reshape(*lead, -1)
        return logits, feas


class CriticNet(_Flat):
    """(heightmap, box) -> V(s) [..., 1]."""

    def __init__(self, bin_size, width: int = 32, hidden: int = 128, channels_last: bool = False, bf16: bool = False,
                 features: str = "base"):
        super().__init__(bin_size, channels_last, bf16, features)
        W, L, _ = self.bin_size
        c1, c2 = width // 2, width
        self.width, self.hidden = width, hidden
        self.conv = nn.Sequential(
            nn.Conv2d(n_planes(features), c1, 3, stride=2, padding=1), nn.ReLU(),
            nn.Conv2d(c1, c2, 3, stride=2, padding=1), nn.ReLU(),
            nn.Conv2d(c2, c2, 3, padding=1), nn.ReLU(),
        )
        w4, l4 = (W + 3) // 4, (L + 3) // 4
        self.mlp = nn.Sequential(nn.Linear(c2 * w4 * l4 + 3, hidden), nn.ReLU())
        self.out = nn.Linear(hidden, 1)
        if channels_last:
            self.to(memory_format=torch.channels_last)

    def forward(self, heightmap: torch.Tensor, box: torch.Tensor):
        x, lead = self._inputs(heightmap, box)
        W, L, H = self.bin_size
        b = box.reshape(-1, 3).float() / torch.tensor([W, L, H], dtype=torch.float32, device=box.device)
        with self._autocast(x):
            z = self.conv(x).flatten(1)
            z = self.mlp(torch.cat([z, b.to(z.dtype)], 1))
        return self.out(z.float()).reshape(*lead, 1)  # fp32 output layer


def net_config(actor: ActorNet | None, critic: CriticNet) -> dict:
    """Constructor arguments, stored in checkpoints so a loader rebuilds the same nets."""
    cfg = {"bin_size": list(critic.bin_size),
           "critic": {"width": critic.width, "hidden": critic.hidden, "features": critic.features}}
    if actor is not None:
        cfg["actor"] = {"width": actor.width, "features": actor.features, "arch": actor.arch}
    return cfg

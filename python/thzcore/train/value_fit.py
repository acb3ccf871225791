"""Fitting the learned hover value (:mod:`thzcore.hover_value`) to the core's outages
(:mod:`thzcore.train.hover_data`), in torch; the numpy pilot reads the result.

:class:`TorchHoverValue` is the same forward pass as
:class:`thzcore.hover_value.HoverValueNetwork` on padded antenna slots (a mask marks the
active ones). The loss, on a batch of (topology, point) samples under a random one of the
4 exact mirrors of the square, is the squared error of the per-link log outages plus
that of the network value (their max), both floored at ``hover_value.LOG_FLOOR``: below
it a link cannot be the one that decides the max near any useful hover point. Adam with
a step size falling linearly to a tenth; batches from a generator seeded by the training
seed, so the fit is a function of its seed and data.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
from torch import nn

from ..hover_value import (
    GAIN_FLOOR,
    LOG_FLOOR,
    OWN_FEATURES,
    PAIR_CLIP,
    PAIR_FEATURES,
    PAIR_SCALE,
    HoverValueNetwork,
    SnrModel,
)
from .demonstrations import MIRRORS
from .hover_data import HoverData


def _mlp(widths: list[int], relu_last: bool) -> nn.Sequential:
    layers: list[nn.Module] = []
    for k in range(len(widths) - 1):
        layers.append(nn.Linear(widths[k], widths[k + 1]))
        if k < len(widths) - 2 or relu_last:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


def torch_features(
    snr: SnrModel, points: torch.Tensor, sbs: torch.Tensor, mask: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """:func:`thzcore.hover_value.features` on a batch: points (B, 3), sbs (B, m, 2),
    mask (B, m) -> own (B, m, 5), pair (B, m, m, 4) and the pair mask (B, m, m)."""
    b, m = sbs.shape[:2]
    d = torch.cat([sbs - points[:, None, 0:2], -points[:, None, 2:3].expand(b, m, 1)], dim=2)
    length = d.norm(dim=2)
    u = d / length[:, :, None]
    elevation = torch.asin((points[:, 2:3] / length).clamp(-1.0, 1.0))
    horiz = (u[:, :, 0] ** 2 + u[:, :, 1] ** 2).sqrt()
    below = horiz < 1e-9
    safe = torch.where(below, torch.ones_like(horiz), horiz)
    xp = torch.stack(
        [
            torch.where(below, torch.ones_like(horiz), -u[:, :, 1] / safe),
            torch.where(below, torch.zeros_like(horiz), u[:, :, 0] / safe),
            torch.zeros_like(horiz),
        ],
        dim=2,
    )
    yp = torch.cross(u, xp, dim=2)
    cx = torch.bmm(u, xp.transpose(1, 2))
    cy = torch.bmm(u, yp.transpose(1, 2))
    cos = torch.bmm(u, u.transpose(1, 2)).clamp(-1.0, 1.0)
    n = float(snr.n_uav)
    gain = (torch.sinc(n * cx / 2.0) / torch.sinc(cx / 2.0) * torch.sinc(n * cy / 2.0) / torch.sinc(cy / 2.0)) ** 2
    eye = torch.eye(m, dtype=points.dtype, device=points.device)
    pair_mask = mask[:, :, None] * mask[:, None, :] * (1.0 - eye)
    interference = (gain * pair_mask).sum(dim=2)
    sx, sy = n * torch.sin(0.5 * math.pi * cx), n * torch.sin(0.5 * math.pi * cy)
    envelope = (1.0 / (sx * sx).clamp(min=1.0) / (sy * sy).clamp(min=1.0) * pair_mask).sum(dim=2)
    log_snr = snr.log_c0 - 2.0 * torch.log(length) - snr.k_abs * length
    noise = torch.exp(-log_snr)
    log_sinr = -torch.log(interference + noise)
    log_sinr_envelope = -torch.log(envelope + noise)
    t = math.log(snr.los_a) - snr.los_b * (torch.rad2deg(elevation) - snr.los_a)
    log_nlos = -torch.nn.functional.softplus(-t)
    own = torch.stack(
        [
            torch.log(length / 100.0),
            elevation,
            log_nlos / 5.0,
            log_snr / 10.0,
            log_sinr / 10.0,
            log_sinr_envelope / 10.0,
        ],
        dim=2,
    )
    pair = torch.stack(
        [
            (PAIR_SCALE * cx).clamp(-PAIR_CLIP, PAIR_CLIP),
            (PAIR_SCALE * cy).clamp(-PAIR_CLIP, PAIR_CLIP),
            torch.acos(cos) * (18.0 / math.pi),
            torch.log10(gain.clamp(min=GAIN_FLOOR)) / 8.0,
        ],
        dim=3,
    )
    return own, pair, pair_mask


class TorchHoverValue(nn.Module):
    """The hover value on padded slots (module docstring)."""

    def __init__(self, snr: SnrModel, pair: tuple[int, ...] = (32, 32), link: tuple[int, ...] = (64, 64)):
        super().__init__()
        self.snr = snr
        self.pair = _mlp([PAIR_FEATURES, *pair], relu_last=True)
        self.link = _mlp([OWN_FEATURES + (pair[-1] if pair else 0), *link, 1], relu_last=False)

    def per_link(self, points: torch.Tensor, sbs: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """Predicted log outage (B, m) of every slot (inactive slots: -inf)."""
        own, pair, pair_mask = torch_features(self.snr, points, sbs, mask)
        if len(self.pair) > 0:
            own = torch.cat([own, (self.pair(pair) * pair_mask[:, :, :, None]).sum(dim=2)], dim=2)
        h = self.link(own).squeeze(2)
        return torch.where(mask > 0.5, h, torch.full_like(h, -math.inf))

    def forward(self, points: torch.Tensor, sbs: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """Predicted log network outage (B,): the max over the active links."""
        return self.per_link(points, sbs, mask).max(dim=1).values


def _linears(module: nn.Module) -> list[nn.Linear]:
    return [m for m in module.modules() if isinstance(m, nn.Linear)]


def to_numpy(model: TorchHoverValue) -> HoverValueNetwork:
    def layers(mod: nn.Module) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
        return tuple(
            (
                lin.weight.detach().cpu().numpy().astype(np.float64),
                lin.bias.detach().cpu().numpy().astype(np.float64),
            )
            for lin in _linears(mod)
        )

    return HoverValueNetwork(model.snr, layers(model.pair), layers(model.link))


def export_arrays(model: TorchHoverValue) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """The value's arrays (``value/pair*``, ``value/link*``) and header for a pilot file."""
    arrays: dict[str, np.ndarray] = {}
    for prefix, mod in (("value/pair", model.pair), ("value/link", model.link)):
        for k, lin in enumerate(_linears(mod)):
            arrays[f"{prefix}{k}.weight"] = lin.weight.detach().cpu().numpy()
            arrays[f"{prefix}{k}.bias"] = lin.bias.detach().cpu().numpy()
    meta = {
        "snr": model.snr.to_dict(),
        "pair_layers": len(_linears(model.pair)),
        "link_layers": len(_linears(model.link)),
    }
    return arrays, meta


class _Tensors:
    """The data as tensors, one row per (topology, point)."""

    def __init__(self, data: HoverData, area: float):
        self.sbs = torch.as_tensor(data.sbs[data.topo], dtype=torch.float32)
        counts = data.counts[data.topo]
        self.mask = torch.as_tensor(np.arange(data.sbs.shape[1])[None, :] < counts[:, None], dtype=torch.float32)
        self.points = torch.as_tensor(data.points, dtype=torch.float32)
        self.target = torch.as_tensor(np.log(np.maximum(data.per_link, 1e-12)), dtype=torch.float32)
        self.signs = torch.as_tensor(np.array(MIRRORS), dtype=torch.float32)
        self.centre = area / 2.0

    def batch(self, rows: torch.Tensor, mirror: torch.Tensor) -> tuple[torch.Tensor, ...]:
        sign = self.signs[mirror]  # (B, 2)
        sbs = self.centre + sign[:, None, :] * (self.sbs[rows] - self.centre)
        pts = self.points[rows].clone()
        pts[:, 0:2] = self.centre + sign * (pts[:, 0:2] - self.centre)
        # padded slots stay at the origin mirror-free (masked anyway)
        return pts, sbs, self.mask[rows], self.target[rows]


def loss_of(
    model: TorchHoverValue, pts: torch.Tensor, sbs: torch.Tensor, mask: torch.Tensor, target: torch.Tensor
) -> torch.Tensor:
    """Floored squared error of the per-link values (active links) plus that of the max."""
    pred = model.per_link(pts, sbs, mask)
    active = mask > 0.5
    p_link = torch.where(active, pred, torch.full_like(pred, LOG_FLOOR)).clamp(min=LOG_FLOOR)
    t_link = torch.where(active, target, torch.full_like(target, LOG_FLOOR)).clamp(min=LOG_FLOOR)
    per = ((p_link - t_link) ** 2 * mask).sum() / mask.sum()
    t_net = torch.where(active, target, torch.full_like(target, -math.inf)).max(dim=1).values.clamp(min=LOG_FLOOR)
    net = ((pred.max(dim=1).values.clamp(min=LOG_FLOOR) - t_net) ** 2).mean()
    return per + net


def evaluate(model: TorchHoverValue, data: HoverData, area: float, rows: int = 20000) -> float:
    """RMS error of the predicted log network outage on the first ``rows`` samples of
    ``data`` (identity mirror), both floored at ``LOG_FLOOR``."""
    t = _Tensors(data, area)
    n = min(rows, len(data))
    idx = torch.arange(n)
    pts, sbs, mask, target = t.batch(idx, torch.zeros(n, dtype=torch.long))
    with torch.no_grad():
        pred = model(pts, sbs, mask).clamp(min=LOG_FLOOR)
    tn = torch.where(mask > 0.5, target, torch.full_like(target, -math.inf)).max(dim=1).values.clamp(min=LOG_FLOOR)
    return float(((pred - tn) ** 2).mean().sqrt())


def fit(
    data: HoverData,
    snr: SnrModel,
    seed: int,
    steps: int,
    pair: tuple[int, ...] = (32, 32),
    link: tuple[int, ...] = (64, 64),
    batch_size: int = 256,
    learning_rate: float = 1e-3,
    progress: bool = False,
) -> tuple[TorchHoverValue, list[float]]:
    """A fitted value (module docstring) and its losses per step."""
    from tqdm import tqdm

    torch.manual_seed(int(seed))
    model = TorchHoverValue(snr, pair, link)
    t = _Tensors(data, snr.box[0])
    gen = torch.Generator().manual_seed(int(seed))
    opt = torch.optim.Adam(model.parameters(), lr=learning_rate)
    losses = []
    for step in tqdm(range(int(steps)), desc="hover value", disable=not progress, leave=False):
        for group in opt.param_groups:
            group["lr"] = learning_rate * (1.0 - 0.9 * step / max(1, steps))
        rows = torch.randint(0, len(data), (batch_size,), generator=gen)
        mirror = torch.randint(0, len(MIRRORS), (batch_size,), generator=gen)
        loss = loss_of(model, *t.batch(rows, mirror))
        opt.zero_grad()
        loss.backward()  # type: ignore[no-untyped-call]
        opt.step()
        losses.append(float(loss.item()))
    return model, losses


__all__ = ["TorchHoverValue", "evaluate", "export_arrays", "fit", "loss_of", "to_numpy", "torch_features"]


VALUE_FILE = "hover_value.npz"
"""The fitted value in a run directory, read back on resume."""


def load_or_fit(
    run_dir: Any, scenario: Any, cfg: Any, seed: int, progress: bool = False
) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """The run's hover value as pilot-file arrays and header (``cfg`` a
    :class:`thzcore.train.config.FullConfig` with ``hover_value_topologies > 0``): read back
    from ``run_dir / VALUE_FILE`` when it was fitted with the same settings, else its data
    generated (or resumed, :func:`thzcore.train.hover_data.generate`) and fitted, and
    saved there."""
    import json
    from pathlib import Path

    from .hover_data import generate

    settings = {
        "seed": int(seed),
        "topologies": cfg.hover_value_topologies,
        "spread": cfg.value_spread,
        "focus": cfg.value_focus,
        "steps": cfg.value_steps,
        "pair": list(cfg.value_pair),
        "link": list(cfg.value_link),
        "geometry": cfg.geometry,
        "torch_threads": cfg.torch_threads,
        "scenario": scenario.to_dict(),
    }
    path = None if run_dir is None else Path(run_dir) / VALUE_FILE
    if path is not None and path.exists():
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            if meta.get("settings") == settings:
                return {k: np.array(z[k]) for k in z.files if k != "meta"}, meta
    snr = SnrModel.of(scenario)
    data = generate(
        scenario,
        seed,
        cfg.hover_value_topologies,
        cfg.value_spread,
        cfg.value_focus,
        cfg.geometry,
        run_dir=None if run_dir is None else Path(run_dir),
        progress=progress,
    )
    torch.set_num_threads(cfg.torch_threads)
    with torch.random.fork_rng(devices=[]):  # TD3's own draws stay those of a run without the value
        model, losses = fit(
            data, snr, seed, cfg.value_steps, tuple(cfg.value_pair), tuple(cfg.value_link), progress=progress
        )
    arrays, meta = export_arrays(model)
    meta["settings"] = settings
    meta["samples"] = len(data)
    meta["final_loss"] = float(np.mean(losses[-min(500, len(losses)) :]))
    if path is not None:
        tmp = path.with_name("tmp-" + path.name)
        with open(tmp, "wb") as fh:
            payload: dict[str, Any] = {"meta": np.array(json.dumps(meta)), **arrays}
            np.savez(fh, **payload)
        tmp.replace(path)
    return arrays, meta

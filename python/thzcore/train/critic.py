"""A critic that knows the waypoint is a place: ``Q(s, w) = T(s, w) + kappa R(w; SBSs)``.

With the waypoint action and the waypoint potential (:mod:`thzcore.train.shaping`), most
of the action's value is the reward of hovering at the waypoint ``w``,
``kappa r'(w)`` with ``kappa = gamma / (1 - gamma)``; the rest ``T`` is what the flight
to it costs. So each twin critic is the SB3 critic ``T`` (an MLP on the observation's
features and the action) plus a *hover-value head* ``R`` that sees the SBSs from ``w``:

* per link ``i`` (active slot): the link from ``w``, ``log(L_i / 100 m)`` and its
  elevation (rad), and its direction ``u_i``;
* per ordered pair ``(i, j)``: where ``S_i`` lies in the panel frame of antenna ``j``
  (``x'_j = e_z x u_j`` normalised, ``y'_j = u_j x x'_j``, docs/model.md#geometry):
  ``10 u_i . x'_j`` and ``10 u_i . y'_j`` (the array factor's side lobes repeat every
  0.1 in these for N = 20), clipped to [-4, 4], and their angle in units of 10 deg.
  That is what the interference of antenna ``j`` at ``S_i`` depends on;
* ``h_i = link([own_i, sum_j psi(pair_ij)])``, and ``R = min_i h_i`` over the active links
  (``-ln max_i P_i = min_i -ln P_i``).

The head is invariant to the slot order and to a translation of the whole scene, as the
outage is. It is part of the critic only: the actor, which the pilot ships, is
unchanged. The geometry needs the box (``area_m``, ``h_min``, ``h_max``) to turn the
normalised observation into metres.
"""

from __future__ import annotations

import math
from typing import Any

import torch
from gymnasium import spaces
from stable_baselines3.common.policies import ContinuousCritic
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, create_mlp
from stable_baselines3.td3.policies import Actor, TD3Policy
from torch import nn

from ..observation import SLOT_FEATURES
from .encoder import SlotSetExtractor

PAIR_SCALE = 10.0
PAIR_CLIP = 4.0
BIG = 1e6


def hover_geometry(
    obs: torch.Tensor, action: torch.Tensor, m_u: int, n_global: int, box: tuple[float, float, float]
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """The head's inputs seen from the waypoint: per-link ``own`` (B, m, 3), per-pair
    ``pair`` (B, m, m, 3), the pair mask (B, m, m) and the link mask (B, m)."""
    area, h_min, h_max = box
    slots = obs[:, n_global:].reshape(-1, m_u, SLOT_FEATURES)
    mask = slots[:, :, 2]
    # SBS positions and the waypoint in metres.
    sbs = (obs[:, None, 0:2] + 2.0 * slots[:, :, 0:2] + 1.0) * (area / 2.0)
    wxy = (action[:, 0:2] + 1.0) * (area / 2.0)
    wz = h_min + (action[:, 2:3] + 1.0) * ((h_max - h_min) / 2.0)
    d = torch.cat([sbs - wxy[:, None, :], -wz[:, None, :].expand(-1, m_u, 1)], dim=2)  # (B, m, 3)
    length = d.norm(dim=2).clamp(min=1e-6)
    u = d / length[:, :, None]
    own = torch.stack([torch.log(length / 100.0), torch.asin((wz / length).clamp(-1.0, 1.0)), mask], dim=2)
    # Panel frame of antenna j: x' = normalize(e_z x u_j) = normalize((-u_y, u_x, 0)).
    xp = torch.stack([-u[:, :, 1], u[:, :, 0], torch.zeros_like(u[:, :, 0])], dim=2)
    xp = xp / xp.norm(dim=2, keepdim=True).clamp(min=1e-9)
    yp = torch.cross(u, xp, dim=2)
    cx = torch.bmm(u, xp.transpose(1, 2))  # [b, i, j] = u_i . x'_j
    cy = torch.bmm(u, yp.transpose(1, 2))
    cos = torch.bmm(u, u.transpose(1, 2)).clamp(-1.0, 1.0)
    angle = torch.acos(cos) * (18.0 / math.pi)  # units of 10 deg
    pair = torch.stack(
        [(PAIR_SCALE * cx).clamp(-PAIR_CLIP, PAIR_CLIP), (PAIR_SCALE * cy).clamp(-PAIR_CLIP, PAIR_CLIP), angle], dim=3
    )
    eye = torch.eye(m_u, device=obs.device, dtype=obs.dtype)
    pair_mask = mask[:, :, None] * mask[:, None, :] * (1.0 - eye)
    return own, pair, pair_mask, mask


class HoverValue(nn.Module):
    """``R(w; SBSs)``: the learned hover reward at the waypoint (module docstring), from
    the inputs of :func:`hover_geometry`."""

    def __init__(self, pair: tuple[int, ...] = (32, 32), link: tuple[int, ...] = (64, 64)):
        super().__init__()
        self.pair = nn.Sequential(*create_mlp(3, pair[-1], list(pair[:-1]), nn.ReLU), nn.ReLU())
        self.link = nn.Sequential(*create_mlp(3 + pair[-1], 1, list(link), nn.ReLU))

    def forward(
        self, own: torch.Tensor, pair: torch.Tensor, pair_mask: torch.Tensor, mask: torch.Tensor
    ) -> torch.Tensor:
        interference = (self.pair(pair) * pair_mask[:, :, :, None]).sum(dim=2)  # (B, m, P)
        h = self.link(torch.cat([own, interference], dim=2)).squeeze(2)  # (B, m)
        h = torch.where(mask > 0.5, h, torch.full_like(h, BIG))
        return h.min(dim=1, keepdim=True).values


class WaypointCritic(ContinuousCritic):
    """SB3's twin critic plus one :class:`HoverValue` head per twin (module docstring)."""

    def __init__(
        self,
        observation_space: spaces.Space[Any],
        action_space: spaces.Box,
        net_arch: list[int],
        features_extractor: BaseFeaturesExtractor,
        features_dim: int,
        activation_fn: type[nn.Module] = nn.ReLU,
        normalize_images: bool = True,
        n_critics: int = 2,
        share_features_extractor: bool = True,
        m_u: int = 6,
        box: tuple[float, float, float] = (150.0, 30.0, 130.0),
        kappa: float = 9.0,
        pair: tuple[int, ...] = (32, 32),
        link: tuple[int, ...] = (64, 64),
    ):
        super().__init__(
            observation_space,
            action_space,
            net_arch,
            features_extractor,
            features_dim,
            activation_fn,
            normalize_images,
            n_critics,
            share_features_extractor,
        )
        self.m_u = m_u
        shape = observation_space.shape
        assert shape is not None, "the observation space has a shape"
        self.n_global = int(shape[0]) - SLOT_FEATURES * m_u
        self.box = (float(box[0]), float(box[1]), float(box[2]))
        self.kappa = float(kappa)
        self.hover_heads: list[HoverValue] = []
        for idx in range(n_critics):
            head = HoverValue(tuple(pair), tuple(link))
            self.add_module(f"rf{idx}", head)
            self.hover_heads.append(head)

    def forward(self, obs: torch.Tensor, actions: torch.Tensor) -> tuple[torch.Tensor, ...]:
        with torch.set_grad_enabled(not self.share_features_extractor):
            features = self.extract_features(obs, self.features_extractor)
        q_in = torch.cat([features, actions], dim=1)
        geo = hover_geometry(obs, actions, self.m_u, self.n_global, self.box)  # once for both twins
        return tuple(q(q_in) + self.kappa * r(*geo) for q, r in zip(self.q_networks, self.hover_heads, strict=True))

    def q1_forward(self, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            features = self.extract_features(obs, self.features_extractor)
        geo = hover_geometry(obs, actions, self.m_u, self.n_global, self.box)
        q: torch.Tensor = self.q_networks[0](torch.cat([features, actions], dim=1))
        r: torch.Tensor = self.hover_heads[0](*geo)
        return q + self.kappa * r


class WaypointTD3Policy(TD3Policy):
    """TD3's policy with :class:`WaypointCritic` (``hover_value`` in the policy kwargs:
    ``m_u``, ``box``, ``kappa``, ``pair``, ``link``; None: SB3's critic) and, with
    ``actor_features`` (the keyword arguments of a :class:`SlotSetExtractor`), an actor
    whose encoder differs from the critic's (``topology_only``)."""

    def __init__(
        self,
        *args: Any,
        hover_value: dict[str, Any] | None = None,
        actor_features: dict[str, Any] | None = None,
        **kwargs: Any,
    ):
        self.hover_value = None if hover_value is None else dict(hover_value)
        self.actor_features = None if actor_features is None else dict(actor_features)
        super().__init__(*args, **kwargs)

    def make_actor(self, features_extractor: BaseFeaturesExtractor | None = None) -> Actor:
        if self.actor_features is None or features_extractor is not None:
            return super().make_actor(features_extractor)
        extractor = SlotSetExtractor(self.observation_space, **self.actor_features)  # type: ignore[arg-type]
        actor_kwargs = self._update_features_extractor(self.actor_kwargs, extractor)
        return Actor(**actor_kwargs).to(self.device)

    def make_critic(self, features_extractor: BaseFeaturesExtractor | None = None) -> ContinuousCritic:
        if self.hover_value is None:
            return super().make_critic(features_extractor)
        critic_kwargs = self._update_features_extractor(self.critic_kwargs, features_extractor)
        return WaypointCritic(**critic_kwargs, **self.hover_value).to(self.device)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data["hover_value"] = self.hover_value
        data["actor_features"] = self.actor_features
        return data


__all__ = ["HoverValue", "WaypointCritic", "WaypointTD3Policy", "hover_geometry"]

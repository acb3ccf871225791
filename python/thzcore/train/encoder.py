"""The permutation-invariant observation encoder of the full variant (Deep Sets over the
antenna slots), as a stable-baselines3 features extractor.

An SBS may sit in any of the ``m_u`` antenna slots (the change process fills the lowest
free slot), so the best hover point cannot depend on the slot order. The encoder maps
every active slot through the same small network ``phi`` and pools over the active slots
(masked mean and max), so the features, and everything after them, are the same for any
slot order. :class:`thzcore.pilot.PilotNetwork` reproduces this forward pass in numpy.

Per-slot input (``5 + n_global`` numbers): the SBS's absolute position in normalised
coordinates (``x_u_norm + 2 dx``, ``y_u_norm + 2 dy``), its position relative to the UAV
(``dx``, ``dy``), its link's log-outage feature, and the observation's global part (the
UAV's normalised position and velocity, and the waypoint with the waypoint action), so
``phi`` sees the geometry of the link, not only the SBS. Features:
``[global part, mean_j phi_j, max_j phi_j, n_active / m_u]``.

With ``topology_only`` (the waypoint pilot's actor) the encoder sees nothing but the
network: per slot its absolute position, features ``[mean_j phi_j, max_j phi_j,
n_active / m_u]``. The UAV's own state, the outages it measures and its last waypoint
are left out, so the waypoint it commands is a function of the topology alone: it does
not move while the UAV flies to it (no feedback loop through the flight), and the
flight is the tracker's straight minimum-time flight.
"""

from __future__ import annotations

from collections.abc import Sequence

import gymnasium as gym
import torch
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

from ..observation import SLOT_FEATURES


def slot_inputs(
    obs: torch.Tensor, m_u: int, n_global: int, topology_only: bool = False
) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-slot inputs (batch, m_u, 5 + n_global), or (batch, m_u, 2) with
    ``topology_only``, and the (batch, m_u, 1) mask."""
    glob = obs[:, :n_global]
    slots = obs[:, n_global:].reshape(-1, m_u, SLOT_FEATURES)
    rel = slots[:, :, 0:2]
    mask = slots[:, :, 2:3]
    absolute = glob[:, None, 0:2] + 2.0 * rel
    if topology_only:
        return absolute * mask, mask
    inputs = torch.cat([absolute, rel, slots[:, :, 3:4], glob[:, None, :].expand(-1, m_u, -1)], dim=2)
    return inputs, mask


class SlotSetExtractor(BaseFeaturesExtractor):
    """Deep Sets features of the full variant's observation (see the module docstring)."""

    def __init__(
        self, observation_space: gym.spaces.Box, m_u: int, phi: Sequence[int] = (64, 64), topology_only: bool = False
    ):
        widths = [int(w) for w in phi]
        if not widths:
            raise ValueError("phi must have at least one layer width")
        n_global = int(observation_space.shape[0]) - SLOT_FEATURES * m_u
        if n_global not in (6, 9):
            raise ValueError(f"observation shape {observation_space.shape} does not match m_u = {m_u}")
        super().__init__(observation_space, features_dim=(0 if topology_only else n_global) + 2 * widths[-1] + 1)
        self.m_u = m_u
        self.n_global = n_global
        self.topology_only = topology_only
        layers: list[nn.Module] = []
        width_in = 2 if topology_only else 5 + n_global
        for w in widths:
            layers += [nn.Linear(width_in, w), nn.ReLU()]
            width_in = w
        self.phi = nn.Sequential(*layers)

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        inputs, mask = slot_inputs(observations, self.m_u, self.n_global, self.topology_only)
        h = self.phi(inputs) * mask  # ReLU output >= 0, so a zeroed slot never wins the max
        count = mask.sum(dim=1)
        mean = h.sum(dim=1) / count.clamp(min=1.0)
        peak = h.max(dim=1).values
        parts = [mean, peak, count / self.m_u]
        if not self.topology_only:
            parts.insert(0, observations[:, : self.n_global])
        return torch.cat(parts, dim=1)

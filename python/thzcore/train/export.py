"""From a stable-baselines3 TD3 model of the full variant to a pilot file that flies with
numpy only (:mod:`thzcore.pilot`), and back (the warm start of Algorithm 1)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from torch import nn

from .. import pilot as pilot_file
from ..scenario import Scenario
from .encoder import SlotSetExtractor


def _linears(module: nn.Module) -> list[nn.Linear]:
    return [m for m in module.modules() if isinstance(m, nn.Linear)]


def _put(arrays: dict[str, np.ndarray], prefix: str, layers: list[nn.Linear]) -> None:
    for k, lin in enumerate(layers):
        arrays[f"{prefix}{k}.weight"] = lin.weight.detach().cpu().numpy()
        arrays[f"{prefix}{k}.bias"] = lin.bias.detach().cpu().numpy()


def _encoder(extractor: nn.Module) -> tuple[str, list[nn.Linear]]:
    if isinstance(extractor, SlotSetExtractor):
        return "deepsets", _linears(extractor.phi)
    if not _linears(extractor):  # SB3's FlattenExtractor: the observation itself
        return "flat", []
    raise TypeError(f"cannot export a features extractor of type {type(extractor).__name__}")


def pilot_arrays(model: Any, critics: bool = True) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """The actor's arrays (``phi*``, ``mu*``), optionally every tensor of the critic
    (``critic/<state-dict key>``, for the warm start), and the header fields describing
    the layers."""
    policy = model.policy
    actor = policy.actor
    encoder, phi = _encoder(actor.features_extractor)
    mu = _linears(actor.mu)
    arrays: dict[str, np.ndarray] = {}
    _put(arrays, "phi", phi)
    _put(arrays, "mu", mu)
    meta: dict[str, Any] = {
        "encoder": encoder,
        "phi_layers": len(phi),
        "mu_layers": len(mu),
        "topology_only": bool(getattr(actor.features_extractor, "topology_only", False)),
    }
    if encoder == "deepsets":
        meta["phi_widths"] = [lin.out_features for lin in phi]
    meta["net_arch"] = [lin.out_features for lin in mu[:-1]]
    if critics:
        for key, value in policy.critic.state_dict().items():
            arrays[f"critic/{key}"] = value.detach().cpu().numpy()
        meta["critics"] = len(policy.critic.q_networks)
    return arrays, meta


def export_pilot(
    model: Any,
    path: str | Path,
    scenario: Scenario,
    action: str,
    geometry: str,
    extra: dict[str, Any],
    value: tuple[dict[str, np.ndarray], dict[str, Any]] | None = None,
) -> Path:
    """Writes ``model``'s actor (and critics) as a pilot file at ``path``, with the learned
    hover value ``value`` (arrays and header of :func:`thzcore.train.value_fit.load_or_fit`)
    if given."""
    arrays, meta = pilot_arrays(model)
    if value is not None:
        arrays.update(value[0])
        meta["hover_value"] = value[1]
    meta.update(
        action=action,
        m_u=scenario.m_u,
        scenario=scenario.to_dict(),
        geometry=geometry,
        **{k: v for k, v in extra.items()},
    )
    return pilot_file.save(path, arrays, meta)


def _load_linears(layers: list[nn.Linear], arrays: dict[str, np.ndarray], prefix: str) -> None:
    import torch

    for k, lin in enumerate(layers):
        w, b = arrays[f"{prefix}{k}.weight"], arrays[f"{prefix}{k}.bias"]
        if tuple(w.shape) != tuple(lin.weight.shape) or tuple(b.shape) != tuple(lin.bias.shape):
            raise ValueError(
                f"pilot layer {prefix}{k} has shape {w.shape}, the model expects {tuple(lin.weight.shape)}"
            )
        with torch.no_grad():
            lin.weight.copy_(torch.as_tensor(w))
            lin.bias.copy_(torch.as_tensor(b))


def load_into(model: Any, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> None:
    """Copies a pilot file's actor and critics into ``model`` (built with the same
    architecture) and its target networks."""
    policy = model.policy
    _, phi = _encoder(policy.actor.features_extractor)
    _load_linears(phi, arrays, "phi")
    _load_linears(_linears(policy.actor.mu), arrays, "mu")
    if meta.get("critics"):
        import torch

        state = {k[len("critic/") :]: torch.as_tensor(v) for k, v in arrays.items() if k.startswith("critic/")}
        expected = policy.critic.state_dict()
        if set(state) != set(expected) or any(tuple(state[k].shape) != tuple(expected[k].shape) for k in state):
            raise ValueError("the pilot's critic does not match the model's architecture")
        policy.critic.load_state_dict(state)
    policy.actor_target.load_state_dict(policy.actor.state_dict())
    policy.critic_target.load_state_dict(policy.critic.state_dict())

"""Algorithm 1 warm-started from a pilot (``thz train --init default``).

Algorithm 1 of the paper on one fixed topology (``episodes`` episodes of
``episode_steps`` steps from a fixed start, TD3 with the paper's hyperparameters of
:class:`TD3Config`), but on the full variant's observation and action (the full env with
a fixed topology, :class:`thzcore.envs.UavThzEnv` with ``sbs=``) and with the actor and
the critics initialised from the pilot, whose architecture it keeps. The learner sees the
reward the pilot was trained on (shifted, with the waypoint potential when the pilot used
it), so the critic starts consistent with its targets. No random warm-up steps: the
pilot acts (with the exploration noise) from the first step.

Three things differ from the paper's TD3, all measured on the 5 reproduction topologies
(seeds 1-5, README "Warm start"):

* **A trust region around the pilot as it flies.** The pilot's critic is right only near
  the pilot's own choices (on topology 5 of an earlier pilot its hover value peaked in a
  corner of the box at 3.2x the oracle's outage, its gradient at the pilot's waypoint
  pointing away from the optimum). Plain TD3 follows that critic out of the region it
  knows: hover 1.96x and 3.43x the oracle on topologies 2 and 5 (that pilot alone: 1.14
  and 1.04). So the actor maximises ``Q1(s, a) - trust * ||a - anchor(s)||^2`` (a
  proximal term in normalised action units; the critic's own loss is unchanged).
  The anchor (``anchor=``, :data:`ANCHORS`) is by default the pilot as it is flown, with
  its refinement (``thz fly --refine``): the hover point :func:`thzcore.refine.refine_pilot`
  finds on the run's topology from the pilot's first waypoint, one fixed action for
  every state, at weight :data:`REFINED_TRUST` = 400. Centred on the pilot's raw action
  instead (``anchor="pilot"``, weight :data:`TRUST` = 25, the earlier warm start), the
  warm start cannot leave the pilot's zero-shot basin: with the shipped pilot it hovered
  at 1.198, 1.106, 1.128, 1.027, 1.088x the oracle on topologies 1-5 (the plain-TD3 pilot
  shipped before the demonstrations). Around the refined point with the current pilot:
  1.010, 1.016, 1.015, 1.005, 1.008 (trust 400; at 100, 1.032, 1.022, 1.031, 1.063,
  1.018), converged at episode 1 on every one.
* **A hard ball around the refined anchor, sized by the model.** One weight for every
  topology cannot tell a flat basin from a steep one: with the hover-value pilot at
  trust 400, the critic pulled topology 3's greedy hover point 0.76 m off its anchor,
  where the outage is 5 % higher. So before training, :func:`thzcore.train.trust_radius.
  trust_radius` measures with the deterministic outage how far the UAV can go from the
  anchor, along the compass search's 26 directions, before the outage rises by
  :data:`~thzcore.train.trust_radius.TRUST_RISE` (2 %), and :class:`TrustBall` keeps
  every action flown and every target action within that many metres of the anchor
  (``rise=``; inf: no ball). In the actor's loss the critic judges the projected action
  and the proximal term the actor's own output, so the pull to the anchor is as strong as
  without the ball. The 2 % was set from the held-out topologies' refined anchors (within
  1.3 % of the oracle), not from topologies 1-5: 1.003-1.013x the oracle there with it,
  1.003-1.051 without (README "Warm start").
* **The pilot's target-policy smoothing** (std 0.05, clip 0.1 instead of the paper's 0.2
  and 0.5): with the waypoint action the paper's smoothing averages the hover value over
  about 15 m, where the pilot's critic was trained on 4 m.

The hover point of a waypoint pilot is the last waypoint of the greedy rollout (the
tracker brings the UAV to rest there), flown from the start under the kinematic limits;
the rollout lasts ``GREEDY_STEPS`` steps, so that a pilot that corrects its waypoint in
flight has settled.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from .. import pilot as pilot_file
from .. import plots
from ..observation import normalised_position, position_from_normalised
from ..optimum import min_time_profile, optimum
from ..outage import outage
from ..refine import Refinement, refine_pilot
from ..scenario import Scenario
from ..tracker import fly_path
from .callbacks import EpisodeCheckpoint, EpisodeProgress, EpisodeRecorder
from .config import FullConfig, TD3Config
from .export import load_into
from .interrupt import TrainingInterrupted
from .paper_run import MA_WINDOW, convergence_episode, default_start
from .trust_radius import TRUST_RISE, TrustRadius, trust_radius

GREEDY_STEPS = 60
"""Steps of the greedy rollout of a waypoint pilot: it corrects its waypoint as it flies,
so its hover point is the waypoint it holds once it has settled, not the one of step
``episode_steps`` (the longest minimum-time flight in the box is about 30 s)."""

TRUST = 25.0
"""Weight of the proximal term of the warm actor's objective (module docstring), per unit
of squared normalised action: the critic's gradient at the pilot's waypoint is 5-10 per
unit action, so the actor moves up to about 0.1-0.2 (8-15 m) from the pilot's choice."""


REFINED_TRUST = 400.0
"""Weight of the proximal term around the refined hover point: that anchor is already
within 1 % of the oracle, so the critic's pull away from it is mostly the critic's own
error. With the pilot trained on demonstrations, at 100 the greedy hover point ended
0.6-2.3 m from it on topologies 1-5 and the critic pulled topology 4 to 1.063x the
oracle; at 400, 0.2-1.0 m on topologies 1, 2 and 4 (1.010, 1.016, 1.005x). (With the
pilot shipped before it, 100 gave 1.000-1.040x and 25 pulled topology 4 to 1.070x.)"""


ANCHORS = ("refined", "pilot")
"""Centres of the trust region: ``"refined"``, the hover point of the pilot as it flies
with its refinement (:func:`thzcore.refine.refine_pilot`) on the run's topology, one
fixed action for every state; ``"pilot"``, the pilot's own action in each state."""
DEFAULT_ANCHOR = "refined"
ANCHOR_TRUST = {"refined": REFINED_TRUST, "pilot": TRUST}
"""The default weight of the proximal term for each anchor."""
ANCHOR_RISE: dict[str, float] = {"refined": TRUST_RISE, "pilot": float("inf")}
"""The default outage rise allowed at the edge of the hard trust region for each anchor
(:func:`thzcore.train.trust_radius.trust_radius`; inf: no hard region). The pilot's own
action moves with the state, so that anchor has no single point to measure around."""


def refined_anchor(scenario: Scenario, sbs: np.ndarray, start: np.ndarray, init: str) -> Refinement:
    """The pilot's refined hover point on ``sbs`` from ``start``: the warm start's anchor."""
    pil = pilot_file.load(init)
    if pil.action_mode != "waypoint":
        raise ValueError(f"anchor = 'refined' needs a waypoint pilot, this one acts with {pil.action_mode!r}")
    return refine_pilot(pil, scenario, sbs, start)


class ProximalQ:
    """The critic's ``q1_forward`` (TD3 uses it for the actor's loss only) minus
    ``weight * ||a - anchor(s)||^2``: the actor improves on ``anchor`` where the critic says
    so, without leaving the region where the critic was trained. With ``project`` (a
    :meth:`TrustBall.project`), the critic judges the action as it is flown, projected into
    the ball, and the proximal term the actor's own output: the ball bounds the hover
    point without weakening the pull towards the anchor."""

    def __init__(self, q1_forward: Any, anchor: Any, weight: float, project: Any = None):
        self.q1_forward, self.anchor, self.weight = q1_forward, anchor, float(weight)
        self.project = project

    def __call__(self, obs: Any, actions: Any) -> Any:
        import torch

        with torch.no_grad():
            a0 = self.anchor(obs)
        flown = actions if self.project is None else self.project(actions)
        return self.q1_forward(obs, flown) - self.weight * ((actions - a0) ** 2).sum(dim=1, keepdim=True)


class TrustBall:
    """The hard trust region: :meth:`project` pulls actions (normalised) farther than
    ``radius_m`` metres from ``center`` (normalised, (3,)) back onto that ball along the
    line to the centre, the gradient passing straight through; called as a forward hook
    it projects a module's output (the target actor's). ``half_extent_m`` (3,) converts
    normalised units to metres. It holds no parameters: the networks' state dicts,
    checkpoints and export are unchanged (:func:`hold_in_ball`)."""

    def __init__(self, center: Any, half_extent_m: Any, radius_m: float):
        c, s = np.asarray(center, dtype=np.float32), np.asarray(half_extent_m, dtype=np.float32)
        if c.shape != (3,) or not np.all(np.isfinite(c)) or np.any(np.abs(c) > 1):
            raise ValueError(f"trust ball centre must be one finite action in [-1, 1], got {center!r}")
        if s.shape != (3,) or not np.all(np.isfinite(s)) or np.any(s <= 0):
            raise ValueError(f"half_extent_m must be three finite lengths > 0 m, got {half_extent_m!r}")
        if not (np.isfinite(radius_m) and radius_m >= 0):
            raise ValueError(f"radius_m = {radius_m!r} is out of range: allowed [0, inf) m")
        self.center, self.half_extent_m, self.radius_m = c, s, float(radius_m)

    def project(self, actions: Any) -> Any:
        import torch

        c = torch.as_tensor(self.center, device=actions.device)
        s = torch.as_tensor(self.half_extent_m, device=actions.device)
        offset = actions - c
        metres = (offset * s).norm(dim=1, keepdim=True)
        # scale 1 inside the ball; the radius over the distance outside (the 1e-12 only
        # keeps the unused branch finite at the centre itself)
        scale = torch.clamp(self.radius_m / metres.clamp_min(1e-12), max=1.0)
        # the projected value, the actor's own gradient (straight through): through the
        # projection itself an action outside the ball would get no radial gradient, so the
        # proximal term could never pull it back in and it would stay on the ball's edge
        return actions + (c + offset * scale - actions).detach()

    def __call__(self, module: Any, inputs: Any, output: Any) -> Any:
        return self.project(output)


def hold_in_ball(model: Any, ball: TrustBall) -> None:
    """Every action ``model`` flies or judges comes through ``ball``: the policy's own
    (greedy, and exploring: the noise is added after it), the target actor's (the critic's
    targets) and the critic's input in the actor's loss (:class:`ProximalQ`)."""
    policy = model.policy
    proximal = policy.critic.q1_forward
    if not isinstance(proximal, ProximalQ):
        raise ValueError("a trust ball needs the proximal term (trust > 0)")
    proximal.project = ball.project
    policy.actor_target.mu.register_forward_hook(ball)
    predict = policy._predict
    # an instance attribute, as the proximal term's: the policy's class and state dict are unchanged
    policy._predict = lambda observation, deterministic=False: ball.project(predict(observation, deterministic))


def half_extent_m(scenario: Scenario) -> np.ndarray:
    """Metres per normalised action unit on each axis (:func:`thzcore.observation.normalised_position`)."""
    return np.array([scenario.area_m / 2.0, scenario.area_m / 2.0, (scenario.h_max - scenario.h_min) / 2.0])


class FixedAction:
    """The same normalised action (3,) for every observation: the anchor at one point."""

    def __init__(self, action: Any):
        a = np.asarray(action, dtype=np.float32)
        if a.ndim != 1 or not np.all(np.isfinite(a)) or np.any(np.abs(a) > 1):
            raise ValueError(f"anchor action must be one finite action in [-1, 1], got {action!r}")
        self.action = a

    def __call__(self, obs: Any) -> Any:
        import torch

        return torch.as_tensor(self.action, device=obs.device).expand(obs.shape[0], -1)


def anchor_to_pilot(model: Any, weight: float, action: Any = None) -> None:
    """Adds the proximal term to the actor's loss, towards ``model``'s current actor (a
    frozen copy) or, given ``action`` (normalised, (3,)), towards that fixed action."""
    import copy

    if action is None:
        anchor: Any = copy.deepcopy(model.policy.actor)
        for p in anchor.parameters():
            p.requires_grad_(False)
    else:
        anchor = FixedAction(action)
    critic = model.policy.critic
    # an instance attribute, not a submodule: the critic's state dict (checkpoints, export) is unchanged
    critic.q1_forward = ProximalQ(critic.q1_forward, anchor, weight)


def _pilot_config(meta: dict[str, Any]) -> FullConfig:
    cfg = (meta.get("training") or {}).get("config")
    if cfg is None:
        raise ValueError("the pilot file records no training config, so its architecture is unknown")
    return FullConfig.from_dict(cfg)


def make_warm_env(scenario: Scenario, sbs: np.ndarray, start: np.ndarray, cfg: TD3Config, pilot_cfg: FullConfig) -> Any:
    from ..envs.sb3 import UavThzSb3VecEnv
    from .shaping import LearnerReward

    venv = UavThzSb3VecEnv(
        1,
        outage_seed=int(np.random.default_rng(0).integers(0, 2**62)),
        scenario=scenario,
        action=pilot_cfg.action,
        sbs=sbs,
        start=start,
        horizon_steps=cfg.episode_steps,
        outage_method=cfg.outage_method,
        outage_samples=cfg.outage_samples,
        geometry=cfg.geometry,
    )
    return LearnerReward(venv, scenario.p_out_th, gamma=cfg.gamma if pilot_cfg.shaping else None)


def warm_model(
    env: Any,
    scenario: Scenario,
    cfg: TD3Config,
    init: str,
    seed: int,
    tensorboard_log: str | None,
    exploration_jump: float | None = None,
    gradient_steps: int = 1,
    trust: float = TRUST,
    pilot_smoothing: bool = True,
    anchor_action: Any = None,
) -> tuple[Any, FullConfig]:
    """TD3 with the pilot's architecture, the paper's hyperparameters (but the pilot's
    target-policy smoothing unless ``pilot_smoothing`` is false) and the pilot's weights;
    ``trust > 0`` adds the proximal term to the actor's objective, towards the pilot's own
    action or, given ``anchor_action`` (normalised (3,)), towards that fixed action."""
    from .full import make_model

    meta, arrays = pilot_file.read(pilot_file.resolve(init))
    pilot_cfg = _pilot_config(meta)
    if pilot_cfg.critic == "hover" and abs(cfg.gamma - pilot_cfg.gamma) > 1e-12:
        raise ValueError(
            f"gamma = {cfg.gamma} is out of range for this pilot: its critic was built for gamma = {pilot_cfg.gamma}"
        )
    learner = pilot_cfg.replace(
        learning_rate=cfg.learning_rate,
        gamma=cfg.gamma,
        batch_size=cfg.batch_size,
        buffer_size=cfg.buffer_size,
        tau=cfg.tau,
        policy_delay=cfg.policy_delay,
        target_policy_noise=pilot_cfg.target_policy_noise if pilot_smoothing else cfg.target_policy_noise,
        target_noise_clip=pilot_cfg.target_noise_clip if pilot_smoothing else cfg.target_noise_clip,
        exploration_noise=cfg.exploration_noise,
        learning_starts=0,
        n_envs=1,
        gradient_steps=gradient_steps,
        exploration_jump=pilot_cfg.exploration_jump if exploration_jump is None else exploration_jump,
        torch_threads=cfg.torch_threads,
        device=cfg.device,
        # Algorithm 1 on one topology with its own (proximal) actor objective: the pilot's
        # oracle demonstrations belong to its training, not to the warm start
        demonstrations=0,
    )
    model = make_model(env, scenario, learner, seed, tensorboard_log=tensorboard_log)
    load_into(model, arrays, meta)
    if trust < 0 or not np.isfinite(trust):
        raise ValueError(f"trust = {trust} is out of range: allowed [0, inf)")
    if trust > 0:
        anchor_to_pilot(model, trust, anchor_action)
    return model, pilot_cfg


def greedy_waypoints(model: Any, env: Any, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """The deterministic policy's rollout: positions (steps + 1, 3) and its last action."""
    obs = env.reset()
    points = [env.venv.envs[0].position]
    for _ in range(steps):
        action, _ = model.predict(obs, deterministic=True)
        obs, _, _, infos = env.step(action)
        points.append(np.asarray(infos[0]["position"]))  # the step's own state, before any autoreset
    last = np.clip(np.asarray(action[0], dtype=np.float64), -1.0, 1.0)
    return np.array(points), last


def run_warm(
    scenario: Scenario,
    sbs: np.ndarray,
    cfg: TD3Config,
    init: str,
    seed: int,
    run_dir: Path | None,
    start: np.ndarray | None = None,
    oracle: bool = True,
    progress: bool = True,
    exploration_jump: float | None = None,
    gradient_steps: int = 1,
    trust: float | None = None,
    pilot_smoothing: bool = True,
    anchor: str = DEFAULT_ANCHOR,
    rise: float | None = None,
) -> dict[str, Any]:
    """Trains (warm), flies the greedy hover point, compares with the oracle; writes
    ``result.json``, ``episodes.csv``, the checkpoint and the figures into ``run_dir``.
    ``anchor`` is the centre of the trust region (:data:`ANCHORS`), ``trust`` its weight
    (default :data:`ANCHOR_TRUST` of the anchor; 0: plain TD3 from the pilot), ``rise``
    the outage rise that sizes the hard ball around the refined anchor (default
    :data:`ANCHOR_RISE`; inf: no ball)."""
    from . import checkpoint

    if anchor not in ANCHORS:
        raise ValueError(f"anchor = {anchor!r} is out of range: allowed {list(ANCHORS)}")
    trust = ANCHOR_TRUST[anchor] if trust is None else float(trust)
    if rise is None:
        rise = ANCHOR_RISE[anchor] if trust > 0 else float("inf")  # plain TD3 from the pilot: no region at all
    rise = float(rise)
    if not rise > 0:
        raise ValueError(f"rise = {rise!r} is out of range: allowed (0, inf]")
    if np.isfinite(rise) and (anchor != "refined" or trust <= 0):
        raise ValueError(f"rise = {rise!r} is out of range for anchor = {anchor!r}, trust = {trust}: allowed inf")
    start = default_start(scenario) if start is None else np.asarray(start, dtype=float)
    sbs = np.asarray(sbs, dtype=float)
    pilot_cfg = _pilot_config(pilot_file.read(pilot_file.resolve(init))[0])
    env = make_warm_env(scenario, sbs, start, cfg, pilot_cfg)
    anchored = refined_anchor(scenario, sbs, start, init) if anchor == "refined" and trust > 0 else None
    tb = None if run_dir is None else str(Path(run_dir) / "tb")
    model, pilot_cfg = warm_model(
        env,
        scenario,
        cfg,
        init,
        seed,
        tb,
        exploration_jump=exploration_jump,
        gradient_steps=gradient_steps,
        trust=trust,
        pilot_smoothing=pilot_smoothing,
        anchor_action=None if anchored is None else normalised_position(scenario, anchored.point),
    )
    region: TrustRadius | None = None
    if anchored is not None and np.isfinite(rise):
        region = trust_radius(scenario, sbs, anchored.point, rise=rise, geometry=cfg.geometry)
        center = normalised_position(scenario, anchored.point)
        hold_in_ball(model, TrustBall(center, half_extent_m(scenario), region.radius_m))
    history: list[dict[str, Any]] = []

    def save() -> None:
        if run_dir is not None:
            checkpoint.save(
                run_dir,
                model,
                {
                    "variant": "warm",
                    "init": str(init),
                    "seed": seed,
                    "cfg": cfg.to_dict(),
                    "scenario": scenario.to_dict(),
                    "sbs": sbs.tolist(),
                    "start": start.tolist(),
                    "episodes": history,
                },
            )

    if run_dir is not None:
        Path(run_dir).mkdir(parents=True, exist_ok=True)
    callbacks = [
        EpisodeRecorder(run_dir, history),
        EpisodeCheckpoint(cfg.checkpoint_every, history, save),
        EpisodeProgress(cfg.episodes, history, desc="warm start", disable=not progress),
    ]
    try:
        model.learn(total_timesteps=cfg.episodes * cfg.episode_steps, callback=callbacks, tb_log_name="td3_warm")
    except KeyboardInterrupt:
        save()
        raise TrainingInterrupted(run_dir) from None
    save()
    rewards = [e["reward"] for e in history]

    steps = GREEDY_STEPS if pilot_cfg.action == "waypoint" else cfg.episode_steps
    greedy_env = make_warm_env(scenario, sbs, start, cfg.replace(episode_steps=steps), pilot_cfg)
    waypoints, last = greedy_waypoints(model, greedy_env, steps)
    hover_point = position_from_normalised(scenario, last) if pilot_cfg.action == "waypoint" else waypoints[-1]
    flight = fly_path(scenario, np.array([start, hover_point]))
    opt = optimum(scenario, sbs, start=start, seed=seed, geometry=cfg.geometry) if oracle else None
    n_eval = opt.samples if opt is not None else 500_000
    eval_seed = opt.seed if opt is not None else seed + 1
    hover = outage(scenario, flight.end, sbs, samples=n_eval, seed=eval_seed, geometry=cfg.geometry)
    at_start = outage(scenario, start, sbs, samples=n_eval, seed=eval_seed, geometry=cfg.geometry)
    bound = min_time_profile(float(np.linalg.norm(flight.end - start)), scenario.v_max, scenario.a_max)
    result: dict[str, Any] = {
        "seed": seed,
        "init": str(init),
        "sbs": sbs.tolist(),
        "start": start.tolist(),
        "episodes": len(rewards),
        "episode_rewards": rewards,
        "convergence_episode": convergence_episode(rewards) if len(rewards) >= 2 else None,
        "greedy_waypoints": waypoints.tolist(),
        "hover_point": flight.end.tolist(),
        "hover_rule": "last waypoint" if pilot_cfg.action == "waypoint" else "last position",
        "hover": {"per_link": hover.per_link.tolist(), "max": hover.max, "samples": hover.samples, "seed": hover.seed},
        "start_outage": at_start.max,
        "trajectory_time_s": flight.duration_s,
        "min_time_bound_s": bound.total_time_s,
        "trust": trust,
        "anchor": anchor if trust > 0 else None,
        "anchor_point": None if anchored is None else anchored.point.tolist(),
        "anchor_outage": None if anchored is None else anchored.outage,
        "trust_rise": None if region is None else rise,
        "trust_radius_m": None if region is None else region.radius_m,
        "trust_region": None if region is None else region.to_dict(),
        "target_policy_smoothing": "pilot" if pilot_smoothing else "paper",
        "cfg": cfg.to_dict(),
        "pilot_config": pilot_cfg.to_dict(),
        "scenario": scenario.to_dict(),
    }
    if opt is not None:
        result["oracle"] = {
            "point": opt.point.tolist(),
            "max": opt.max,
            "hover_over_oracle": hover.max / opt.max if opt.max > 0 else None,
        }
        result["baselines"] = {b.name: {"point": b.point.tolist(), "max": b.max} for b in opt.baselines}
    if run_dir is not None:
        run_dir = Path(run_dir)
        plots.plot_rewards(
            rewards, run_dir / "rewards.png", window=MA_WINDOW, title="Algorithm 1 from the pilot: episode reward"
        )
        plots.plot_trajectory_3d(
            scenario,
            sbs,
            flight.positions,
            run_dir / "trajectory.png",
            optimum=None if opt is None else opt.point,
            waypoints=waypoints,
            title=f"warm-started greedy trajectory, T_ep = {flight.duration_s:.1f} s",
        )
        (run_dir / "result.json").write_text(json.dumps(result, indent=1, allow_nan=False))
    return result

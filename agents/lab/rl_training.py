"""Training of the shared RL policy (stable-baselines3 PPO / SAC), ``quad-formation train-rl``.

``train`` runs SB3 on the project's adapter ``agents.lab.sb3_adapter.SwarmVecEnv`` (each quad
of each swarm one slot), on the ``translational`` action mode by default (``[U1, u_x, u_y]``
with the built-in attitude loop; ``thrust_torque`` available), with normalized observations
(``agents.rl.ObservationFeatures``) and actions (``agents.rl.ActionScaling``: desired
accelerations in the translational mode), the "bounded" training reward ``1 - cost /
cost_cap`` with early termination beyond the cap (``SwarmVecEnv``), scaled by SB3's running
return std (``VecNormalize(norm_obs=False)``), an optional behaviour-cloning warm start of
the PPO actor from a PD law (``pretrain_actor``), TensorBoard logging when ``tensorboard``
is installed (extra ``rl``), a tqdm progress bar, periodic evaluation through
``agents.lab.evaluation`` and safetensors checkpoints (``agents.weights_io.save_policy``). Step
counts are agent-steps (one quad, one control step).

Why this recipe: with the env's raw reward (unbounded squared errors) and a random start,
PPO did not improve in 0.4M steps (quads that sag away get costs of 10^3-10^4 per step);
the bounded reward made it learn, and the warm start saves the first ~1M steps. The shipped
policy (``agents/weights/ppo_paper.json`` has the command and metrics; 6M agent-steps, 217 s
of ``learn()`` on one core) reached IAE 1.26 on the paper scenario, seeds 0-9, against 1.51 of
the PID over the same built-in attitude loop (preset ``pid``), with 72 Table 2
violations per episode against the PID's 110.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from agents.rl import ACTIVATIONS, RLPolicy, policy_metadata
from agents.weights_io import save_policy
from quad_formation_env.config import PublicConfig

from .sb3_adapter import EveryCallback, ProgressBarCallback, SwarmVecEnv


@dataclass(frozen=True)
class TrainSettings:
    """What ``train`` runs. Step counts are agent-steps (one quad, one control step)."""

    algorithm: str = "ppo"
    """"ppo" or "sac"."""
    scenario: str = "paper"
    """Training scenario preset (different disturbance seeds than the evaluation's)."""
    action_mode: str = "translational"
    """Env action mode ("translational" or "thrust_torque")."""
    total_steps: int = 2_000_000
    """Agent-steps to train for."""
    num_swarms: int = 16
    """Swarms simulated together (M); SB3 sees M * N slots."""
    seed: int = 0
    """SB3 seed (torch, action sampling) and env seed (swarm m: seed + m)."""
    net_arch: tuple[int, ...] = (64, 64)
    """Hidden layers of the policy (and, separately, the value / Q networks)."""
    activation: str = "tanh"
    """Hidden activation ("tanh" or "relu")."""
    learning_rate: float = 3e-4
    gamma: float = 0.97
    """Discount per control step (0.25 s): a horizon of about 8 s."""
    n_steps: int = 64
    """PPO: rollout length per slot (the rollout has n_steps * M * N samples)."""
    batch_size: int = 1024
    """PPO minibatch / SAC batch size."""
    n_epochs: int = 5
    """PPO epochs per rollout."""
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.0
    log_std_init: float = -1.0
    """Initial log std of PPO's Gaussian (std 0.37 of the [-1, 1] action range)."""
    sac_buffer_size: int = 1_000_000
    sac_gradient_steps: int = 8
    """SAC gradient steps per vector step (M * N transitions)."""
    reward_transform: str = "bounded"
    """Training reward (``SwarmVecEnv``): "bounded" (``1 - cost / cost_cap`` with early termination
    beyond the cap), "log" (``-log(1 + cost)``) or "linear" (the env's own reward)."""
    cost_cap: float = 50.0
    """Per-step cost that ends a training episode under the "bounded" reward."""
    pretrain_steps: int = 0
    """PPO only: agent-steps of behaviour cloning from ``pd_teacher`` before RL (0: none)."""
    normalize_reward: bool = True
    """Scale rewards by a running estimate of the return's std (``VecNormalize``)."""
    eval_every: int = 0
    """Evaluate through ``agents.lab.evaluation`` every this many agent-steps (0: never)."""
    eval_seeds: tuple[int, ...] = (100, 101, 102)
    """Seeds of the periodic evaluation (not the report's 0-9)."""
    checkpoint_every: int = 0
    """Save safetensors checkpoints every this many agent-steps (0: never)."""
    progress: bool = True
    """Show a tqdm progress bar."""
    env_overrides: tuple[tuple[str, Any], ...] = ()
    """Extra ``EnvConfig`` fields for the training env, as (name, value) pairs."""

    def __post_init__(self) -> None:
        if self.algorithm not in ("ppo", "sac"):
            raise ValueError(f"unknown algorithm {self.algorithm!r}; valid: ppo, sac")
        if self.activation not in ACTIVATIONS:
            raise ValueError(f"unknown activation {self.activation!r}; valid: {sorted(ACTIVATIONS)}")
        if self.pretrain_steps and self.algorithm != "ppo":
            raise ValueError("pretrain_steps (the PD-teacher warm start) is implemented for PPO only")
        for name in ("total_steps", "num_swarms", "n_steps", "batch_size", "n_epochs"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"TrainSettings.{name} must be >= 1, got {getattr(self, name)}")


def _model(settings: TrainSettings, venv, tensorboard_log: str | None):
    from stable_baselines3 import PPO, SAC

    arch = list(settings.net_arch)
    act_fn = ACTIVATIONS[settings.activation]
    common = {"learning_rate": settings.learning_rate, "gamma": settings.gamma, "seed": settings.seed,
              "batch_size": settings.batch_size, "tensorboard_log": tensorboard_log, "device": "cpu", "verbose": 0}
    if settings.algorithm == "ppo":
        kwargs = {"net_arch": {"pi": arch, "vf": arch}, "activation_fn": act_fn, "log_std_init": settings.log_std_init}
        return PPO("MlpPolicy", venv, n_steps=settings.n_steps, n_epochs=settings.n_epochs,
                   gae_lambda=settings.gae_lambda,
                   clip_range=settings.clip_range, ent_coef=settings.ent_coef, policy_kwargs=kwargs, **common), {
                       "pi": arch, "vf": arch}
    kwargs = {"net_arch": arch, "activation_fn": act_fn}
    return SAC("MlpPolicy", venv, buffer_size=settings.sac_buffer_size, train_freq=1,
               gradient_steps=settings.sac_gradient_steps, learning_starts=10 * venv.num_envs, policy_kwargs=kwargs,
               **common), arch


def evaluate_model(policy: nn.Module, meta: dict[str, Any], scenario: str = "paper",
                   seeds: Sequence[int] = range(10)) -> dict[str, float]:
    """Mean metrics of a policy network over ``seeds`` through ``agents.lab.evaluation.evaluate``."""
    from .evaluation import evaluate

    def factory(public_config: PublicConfig) -> RLPolicy:
        return RLPolicy.from_network(public_config, policy, meta)

    result = evaluate(factory, scenario, seeds=list(seeds), overrides={"action_mode": meta["action"]["mode"]},
                      record=False)
    return summarize(result)


SUMMARY_METRICS = ("iae", "iae_position", "iae_attitude", "formation_rmse_m", "path_rmse_m", "min_pair_distance_m",
                   "collisions", "comm_losses", "violations", "crashes")


def summarize(result: Any) -> dict[str, float]:
    """Means over seeds of the headline metrics of an ``agents.lab.evaluation.EvaluationResult``."""
    return {k: float(result.summary[k]["mean"]) for k in SUMMARY_METRICS if k in result.summary}


def train(settings: TrainSettings, out_dir: str | Path, name: str | None = None,
          evaluate_fn: Callable[[nn.Module, dict[str, Any]], dict[str, float]] | None = None,
          final_eval_seeds: Sequence[int] | None = None,
          command: str | None = None) -> tuple[Any, dict[str, Any], Path]:
    """Train ``settings.algorithm`` on the shared-policy adapter; save ``<out_dir>/<name>.{safetensors,json}``.

    Args:
        out_dir: where weights, checkpoints (``checkpoints/``) and TensorBoard logs (``tb/``) go.
        name: file stem (default ``<algorithm>_<scenario>``).
        evaluate_fn: ``(policy, metadata) -> metrics`` for the periodic evaluation (default:
            ``evaluate_model`` on ``settings.eval_seeds``).
        final_eval_seeds: seeds of a final evaluation stored in the metadata (None: none).
        command: the command line, recorded in the metadata.
    Returns:
        the SB3 model, the metadata written, the weights prefix.
    """
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    name = name or f"{settings.algorithm}_{settings.scenario}"
    env = SwarmVecEnv(settings.num_swarms, settings.scenario, action_mode=settings.action_mode,
                      reward_transform=settings.reward_transform, cost_cap=settings.cost_cap,
                      **dict(settings.env_overrides))
    venv = VecMonitor(env)
    if settings.normalize_reward:
        venv = VecNormalize(venv, norm_obs=False, norm_reward=True, gamma=settings.gamma)
    tb = None
    if importlib.util.find_spec("tensorboard") is not None:
        tb = str(out / "tb")
    else:
        print("tensorboard not installed (pip install 'quad-formation[rl]'): no TensorBoard logs")
    model, net_arch = _model(settings, venv, tb)
    if settings.pretrain_steps:
        loss = pretrain_actor(model, env, settings.pretrain_steps)
        print(f"actor warm start: {settings.pretrain_steps} agent-steps of the PD teacher, MSE {loss:.2e}")
        env.seed(settings.seed)
        model._last_obs = None  # SB3 resets the env at learn()

    def meta_now(**extra: Any) -> dict[str, Any]:
        training = {**dataclasses.asdict(settings), "steps_done": int(model.num_timesteps), "command": command}
        training["env_overrides"] = {k: v for k, v in settings.env_overrides}
        return policy_metadata(settings.algorithm, model.policy, env.features, env.scaling, env.public_config, net_arch,
                               settings.activation, training=training, **extra)

    evaluate_fn = evaluate_fn or (lambda pol, meta: evaluate_model(pol, meta, settings.scenario, settings.eval_seeds))
    callbacks = []
    if settings.progress:
        callbacks.append(ProgressBarCallback(settings.total_steps, f"{settings.algorithm} {settings.scenario}"))
    if settings.eval_every:
        def periodic(mdl, steps):
            metrics = evaluate_fn(mdl.policy, meta_now())
            print(f"[eval @ {steps} steps] " + ", ".join(f"{k}={v:.4g}" for k, v in metrics.items()), flush=True)
            return metrics

        callbacks.append(EveryCallback(settings.eval_every, periodic, "eval"))
    if settings.checkpoint_every:
        def checkpoint(mdl, steps):
            save_policy(mdl.policy, out / "checkpoints" / f"{name}_{steps}", meta_now())

        callbacks.append(EveryCallback(settings.checkpoint_every, checkpoint, "checkpoint"))
    start = time.perf_counter()
    model.learn(settings.total_steps, callback=callbacks, tb_log_name=name)
    wall = time.perf_counter() - start
    extra: dict[str, Any] = {"wall_time_s": round(wall, 1)}
    if final_eval_seeds is not None:
        extra["evaluation"] = {"scenario": settings.scenario, "seeds": list(final_eval_seeds),
                               "metrics": evaluate_model(model.policy, meta_now(), settings.scenario, final_eval_seeds)}
    meta = meta_now(**extra)
    save_policy(model.policy, out / name, meta)
    return model, meta, out / name


def pd_teacher(features: np.ndarray, kp: float = 1.0, kd: float = 1.6) -> np.ndarray:
    """A PD law on ``ObservationFeatures`` in normalized acceleration actions ``(B, 3)``:
    ``a_des = kp e + kd e_v + a_ref`` (``TUNED_POSITION``'s kp, kd, no integral), divided by
    the 6 m/s^2 action scale. Used only to warm-start the actor (``pretrain_actor``)."""
    f = np.asarray(features, dtype=np.float64)
    acc = kp * 2.0 * f[:, 0:3] + kd * 2.0 * f[:, 3:6] + 4.0 * f[:, 6:9]
    return np.clip(acc / 6.0, -1.0, 1.0).astype(np.float32)


def pretrain_actor(model: Any, env: Any, steps: int, epochs: int = 20, noise: float = 0.1,
                   teacher: Callable[[np.ndarray], np.ndarray] = pd_teacher) -> float:
    """Behaviour cloning warm start: fly ``env`` (a ``SwarmVecEnv``) ``steps`` agent-steps with the
    teacher's actions plus Gaussian noise (std ``noise``, seeded from the model's seed), then fit
    the PPO actor's mean to the teacher's noise-free actions by MSE. Returns the final loss."""
    rng = np.random.default_rng(model.seed)
    obs = env.reset()
    xs, ys = [], []
    for _ in range(max(1, steps // env.num_envs)):
        target = teacher(obs)
        xs.append(obs)
        ys.append(target)
        act = np.clip(target + noise * rng.standard_normal(target.shape), -1.0, 1.0).astype(np.float32)
        obs, _, _, _ = env.step(act)
    x = torch.as_tensor(np.concatenate(xs))
    y = torch.as_tensor(np.concatenate(ys))
    policy = model.policy
    params = list(policy.mlp_extractor.policy_net.parameters()) + list(policy.action_net.parameters())
    opt = torch.optim.Adam(params, lr=1e-3)
    gen = torch.Generator().manual_seed(int(model.seed or 0))
    loss = torch.tensor(0.0)
    for _ in range(epochs):
        perm = torch.randperm(len(x), generator=gen)
        for start in range(0, len(x), 1024):
            idx = perm[start:start + 1024]
            mean = policy.action_net(policy.mlp_extractor.forward_actor(policy.extract_features(x[idx])))
            loss = torch.mean((mean - y[idx]) ** 2)
            opt.zero_grad()
            loss.backward()
            opt.step()
    return float(loss.detach())


# ---------------------------------------------------------------- command line


def train_from_args(args: Any, command: str | None = None) -> dict[str, Any]:
    """Run ``train`` from the parsed ``quad-formation train-rl`` options (``agents.cli.rl``); options
    left ``None`` take the ``TrainSettings`` defaults. Returns the metadata written."""
    torch.set_num_threads(max(1, int(getattr(args, "threads", None) or 1)))
    names = {"algorithm": "algorithm", "scenario": "scenario", "action_mode": "action_mode", "steps": "total_steps",
             "swarms": "num_swarms", "seed": "seed", "pretrain_steps": "pretrain_steps", "lr": "learning_rate",
             "log_std_init": "log_std_init", "eval_every": "eval_every", "checkpoint_every": "checkpoint_every"}
    given = {field: getattr(args, opt) for opt, field in names.items() if getattr(args, opt, None) is not None}
    settings = TrainSettings(**given, progress=not getattr(args, "quiet", False))
    n_eval = getattr(args, "final_eval_seeds", 10)
    seeds = list(range(n_eval)) if n_eval else None
    _, meta, prefix = train(settings, getattr(args, "out", None) or "runs/rl", getattr(args, "name", None),
                            final_eval_seeds=seeds, command=command)
    print(f"wrote {prefix}.safetensors and {prefix}.json ({meta['training']['steps_done']} agent-steps, "
          f"{meta['wall_time_s']} s)")
    if "evaluation" in meta:
        print("evaluation on seeds", seeds, ":", json.dumps(meta["evaluation"]["metrics"]))
    return meta

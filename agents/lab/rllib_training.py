"""RL training beyond one machine: PPO on RLlib (Ray), ``quad-formation train-rl --backend rllib``.

**Env.** ``FeatureParallelEnv`` is the project's PettingZoo ``ParallelEnv`` seen through the
SB3 adapter's maps (``agents.lab.sb3_adapter``): each quad observes ``ObservationFeatures``
``(F,)`` in ``[-5, 5]``, acts in ``[-1, 1]^A`` (``ActionScaling`` to physical units; RLlib's
samples are clipped to the box, as SB3 clips), and gets the adapter's training reward
(``training_reward``: "bounded" by default). As in ``SwarmVecEnv``, the swarm's episode ends
when any quad crashes, exceeds the cost cap or reaches the scenario's end: then every quad is
``truncated`` (so RLlib's ``ParallelPettingZooEnv`` sees ``__all__``) and the quads that
crashed or were capped are also ``terminated`` (no bootstrap). RLlib runs it through its
PettingZoo wrapper ``ray.rllib.env.wrappers.pettingzoo_env.ParallelPettingZooEnv``.

**Shared policy.** One RLModule ``"shared"`` acts for every quad (``policy_mapping_fn``),
RLlib's default PPO network with separate actor and critic MLPs (``net_arch`` hidden units,
``tanh``) and a state-independent log std (``free_log_std``): the same network as SB3's
``ActorCriticPolicy`` with ``net_arch={"pi": arch, "vf": arch}``. Batch sizes count
agent-steps (``count_steps_by="agent_steps"``), like SB3's. ``num_env_runners`` processes
sample in parallel (on a cluster: ``ray_address``), each stepping ``envs_per_runner`` swarms
with one batched forward pass; the learner runs in the driver.

**Files.** ``<out>/checkpoints/iter_<k>/`` (RLlib checkpoints, ``Algorithm.from_checkpoint``
restores them) every ``checkpoint_every`` iterations and at the end, and the export
``<out>/<name>.safetensors + .json`` in the project's RL weights format (``agents.rl``): the
RLlib tensors mapped one to one onto the SB3 policy (``export_policy``), so that
``RLPolicy(config, weights=<out>/<name>)``, ``evaluate`` and ``compare`` run it without Ray.

Needs the extra ``quad-formation[rllib]`` (``ray[rllib]``, which pins its own gymnasium;
``.ci/run`` tests it in a second environment).
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from agents.rl import FEATURE_CLIP, ActionScaling, ObservationFeatures
from quad_formation_env.config import make_config
from quad_formation_env.parallel_env import QuadFormationParallelEnv

from .sb3_adapter import training_reward

RLLIB_EXTRA = "pip install 'quad-formation[rllib]'"
ENV_NAME = "quad_formation_features"
MODULE_ID = "shared"


class FeatureParallelEnv(ParallelEnv):
    """The swarm with normalized features, actions and the training reward (module docstring).

    Args:
        scenario: preset name; ``**overrides`` any ``EnvConfig`` field.
        action_mode: "translational" (default, as SB3's recipe) or "thrust_torque".
        reward_transform, cost_cap: as ``SwarmVecEnv``.
    """

    metadata = {"name": "quad_formation_features_v0", "render_modes": []}

    def __init__(self, scenario: str = "paper", action_mode: str = "translational",
                 reward_transform: str = "bounded", cost_cap: float = 50.0, **overrides: Any) -> None:
        self.env = QuadFormationParallelEnv(config=make_config(scenario, action_mode=action_mode, **overrides))
        self.public_config = self.env.public_config
        self.features = ObservationFeatures.for_config(self.public_config)
        self.scaling = ActionScaling.for_config(self.public_config)
        self.reward_transform, self.cost_cap = reward_transform, float(cost_cap)
        self.possible_agents = list(self.env.possible_agents)
        self.agents: list[str] = []
        self._obs_space = spaces.Box(-FEATURE_CLIP, FEATURE_CLIP, (self.features.size,), dtype=np.float32)
        self._act_space = spaces.Box(-1.0, 1.0, (self.scaling.dim,), dtype=np.float32)

    def observation_space(self, agent: str) -> spaces.Box:
        return self._obs_space

    def action_space(self, agent: str) -> spaces.Box:
        return self._act_space

    def _features(self, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        names = list(obs)
        feats = self.features(np.stack([obs[a] for a in names])) if names else []
        return dict(zip(names, feats, strict=True))

    def reset(self, seed: int | None = None, options: dict | None = None):
        obs, _ = self.env.reset(seed=seed, options=options)
        self.agents = list(self.env.agents)
        return self._features(obs), {a: {} for a in self.agents}

    def step(self, actions: dict[str, np.ndarray]):
        live = list(self.agents)
        phys = self.scaling.to_physical(np.clip(np.stack([actions[a] for a in live]), -1.0, 1.0))
        obs, rew, term, trunc, _ = self.env.step(dict(zip(live, phys, strict=True)))
        r, capped = training_reward(np.array([rew[a] for a in live]), self.reward_transform, self.cost_cap)
        terminated = np.array([term[a] for a in live]) | (capped if capped is not None else False)
        ended = bool(terminated.any() or any(trunc[a] for a in live))
        feats = self._features({a: obs[a] for a in live})
        terms = {a: bool(t) for a, t in zip(live, terminated, strict=True)}
        truncs = {a: ended for a in live}
        self.agents = [] if ended else list(self.env.agents)
        return feats, {a: float(x) for a, x in zip(live, r, strict=True)}, terms, truncs, {a: {} for a in live}

    def close(self) -> None:
        self.env.close()


@dataclass(frozen=True)
class RllibSettings:
    """What ``train`` runs. Step counts are agent-steps (one quad, one control step)."""

    scenario: str = "paper"
    action_mode: str = "translational"
    total_steps: int = 200_000
    """Agent-steps to train for (whole iterations: rounded up to ``train_batch_size``)."""
    num_env_runners: int = 2
    """Sampling processes (0: sample in the driver)."""
    envs_per_runner: int = 8
    """Swarms each env runner steps together (one batched policy forward for all their quads)."""
    seed: int = 0
    net_arch: tuple[int, ...] = (64, 64)
    activation: str = "tanh"
    learning_rate: float = 3e-4
    gamma: float = 0.97
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    train_batch_size: int = 4000
    """Agent-steps per training iteration."""
    minibatch_size: int = 1000
    num_epochs: int = 5
    log_std_init: float = -1.0
    reward_transform: str = "bounded"
    cost_cap: float = 50.0
    checkpoint_every: int = 0
    """Iterations between RLlib checkpoints (0: only at the end)."""

    def __post_init__(self) -> None:
        for name in ("total_steps", "train_batch_size", "minibatch_size", "num_epochs", "envs_per_runner"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"RllibSettings.{name} must be >= 1, got {getattr(self, name)}")
        if self.num_env_runners < 0:
            raise ValueError(f"num_env_runners must be >= 0, got {self.num_env_runners}")
        if self.activation not in ("tanh", "relu"):
            raise ValueError(f"unknown activation {self.activation!r}; valid: relu, tanh")

    def env_config(self) -> dict[str, Any]:
        return {"scenario": self.scenario, "action_mode": self.action_mode,
                "reward_transform": self.reward_transform, "cost_cap": self.cost_cap}


def import_rllib():
    """``ray`` with RLlib, or ``MissingExtraError`` naming the extra."""
    from .executors import MissingExtraError

    try:
        import ray
        import ray.rllib  # noqa: F401
    except ImportError:
        raise MissingExtraError(f"--backend rllib needs RLlib, which is not installed: {RLLIB_EXTRA}") from None
    return ray


def _make_env(env_config: dict[str, Any]):
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

    return ParallelPettingZooEnv(FeatureParallelEnv(**env_config))


def _shared(agent_id: str, *args: Any, **kwargs: Any) -> str:
    return MODULE_ID


def build_config(settings: RllibSettings):
    """The ``PPOConfig`` of ``settings`` (see the module docstring)."""
    import_rllib()
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig
    from ray.tune.registry import register_env

    register_env(ENV_NAME, _make_env)
    model = DefaultModelConfig(fcnet_hiddens=list(settings.net_arch), fcnet_activation=settings.activation,
                               free_log_std=True, vf_share_layers=False)
    return (PPOConfig()
            .environment(ENV_NAME, env_config=settings.env_config())
            .env_runners(num_env_runners=settings.num_env_runners, num_cpus_per_env_runner=1,
                         num_envs_per_env_runner=settings.envs_per_runner)
            .multi_agent(policies={MODULE_ID}, policy_mapping_fn=_shared, count_steps_by="agent_steps")
            .rl_module(model_config=model)
            .training(lr=settings.learning_rate, gamma=settings.gamma, lambda_=settings.gae_lambda,
                      clip_param=settings.clip_range, train_batch_size_per_learner=settings.train_batch_size,
                      minibatch_size=settings.minibatch_size, num_epochs=settings.num_epochs, use_kl_loss=False,
                      entropy_coeff=0.0)
            .debugging(seed=settings.seed))


def learner_state(algo) -> dict[str, np.ndarray]:
    """The learner's ``"shared"`` module weights (actor and critic) as numpy arrays."""
    from ray.rllib.core import COMPONENT_LEARNER, COMPONENT_RL_MODULE

    path = f"{COMPONENT_LEARNER}/{COMPONENT_RL_MODULE}/{MODULE_ID}"
    state = algo.learner_group.get_state(components=path)
    for part in path.split("/"):
        state = state[part]
    return {k: np.asarray(v) for k, v in state.items()}


def sb3_state(rllib: dict[str, np.ndarray], n_layers: int) -> dict[str, Any]:
    """RLlib's default PPO module tensors -> the SB3 ``ActorCriticPolicy`` state dict (same network)."""
    import torch

    out = {}
    for i in range(n_layers):
        for p in ("weight", "bias"):
            out[f"mlp_extractor.policy_net.{2 * i}.{p}"] = rllib[f"encoder.actor_encoder.net.mlp.{2 * i}.{p}"]
            out[f"mlp_extractor.value_net.{2 * i}.{p}"] = rllib[f"encoder.critic_encoder.net.mlp.{2 * i}.{p}"]
    for p in ("weight", "bias"):
        out[f"action_net.{p}"] = rllib[f"pi.net.mlp.0.{p}"]
        out[f"value_net.{p}"] = rllib[f"vf.net.mlp.0.{p}"]
    out["log_std"] = rllib["pi.log_std"]
    return {k: torch.as_tensor(np.array(v, dtype=np.float32)) for k, v in out.items()}


def export_policy(state: dict[str, np.ndarray], settings: RllibSettings, prefix: str | Path,
                  eval_seeds: Sequence[int] | None = None, **extra: Any) -> tuple[Path, Path]:
    """Write RLlib weights ``state`` (``learner_state``) as ``<prefix>.safetensors + .json`` in the
    project's RL weights format; ``extra`` goes into the metadata, and with ``eval_seeds`` the
    exported policy's mean metrics on them (``agents.lab.rl_training.evaluate_model``, without Ray)."""
    from agents.rl import build_policy, policy_metadata
    from agents.weights_io import save_policy

    from .rl_training import evaluate_model

    env = FeatureParallelEnv(**settings.env_config())
    arch = list(settings.net_arch)
    net_arch = {"pi": arch, "vf": arch}
    meta = {"algorithm": "ppo", "network": {"net_arch": net_arch, "activation": settings.activation},
            "observation": {"features": env.features.spec()}, "action": {"dim": env.scaling.dim}}
    policy = build_policy(meta)
    policy.load_state_dict(sb3_state(state, len(arch)), strict=True)
    meta = policy_metadata("ppo", policy, env.features, env.scaling, env.public_config, net_arch, settings.activation,
                           **extra)
    if eval_seeds:
        policy.set_training_mode(False)
        meta["evaluation"] = {"scenario": settings.scenario, "seeds": list(eval_seeds),
                              "metrics": evaluate_model(policy, meta, settings.scenario, eval_seeds)}
    return save_policy(policy, prefix, meta)


def _set_log_std(algo, value: float) -> None:
    """Every learner's ``pi.log_std`` to ``value``, then the env runners get the new weights."""
    def fill(learner) -> None:
        import torch

        with torch.no_grad():
            learner.module[MODULE_ID].pi.log_std.fill_(value)

    algo.learner_group.foreach_learner(fill)
    algo.env_runner_group.sync_weights(from_worker_or_learner_group=algo.learner_group)


def train(settings: RllibSettings, out_dir: str | Path, name: str | None = None, ray_address: str | None = None,
          command: str | None = None, eval_seeds: Sequence[int] | None = None,
          log: Callable[[str], None] = print) -> tuple[dict[str, Any], Path]:
    """Train PPO on RLlib; checkpoints and the exported policy in ``out_dir``. Returns
    ``(metadata written, weights prefix)``. ``ray_address`` connects to a cluster (default: a
    local instance with ``num_env_runners + 1`` CPUs); ``eval_seeds``: a final evaluation of the
    export, stored in its metadata."""
    ray = import_rllib()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    name = name or f"ppo_rllib_{settings.scenario}"
    started = not ray.is_initialized()
    if started:
        kwargs: dict[str, Any] = {"include_dashboard": False, "logging_level": "WARNING"}
        if ray_address:
            kwargs["address"] = ray_address
        else:  # "local": a new instance even when `ray start` left one (or its address file) behind
            kwargs.update(address="local", num_cpus=settings.num_env_runners + 1)
        ray.init(**kwargs)
    try:
        algo = build_config(settings).build_algo()
        _set_log_std(algo, settings.log_std_init)
        t0, it, history = time.perf_counter(), 0, []
        steps = 0
        while steps < settings.total_steps:
            result = algo.train()
            it += 1
            runners = result.get("env_runners", {})
            steps = int(sum(runners.get("num_agent_steps_sampled_lifetime", {}).values()))
            ret = runners.get("episode_return_mean", float("nan"))
            history.append({"iteration": it, "agent_steps": steps, "episode_return_mean": float(ret)})
            log(f"iteration {it}: {steps} agent-steps, episode return mean {float(ret):.4g}, "
                f"{time.perf_counter() - t0:.0f} s")
            if settings.checkpoint_every and it % settings.checkpoint_every == 0:
                algo.save_to_path(str((out / "checkpoints" / f"iter_{it}").resolve()))
        algo.save_to_path(str((out / "checkpoints" / f"iter_{it}").resolve()))
        wall = time.perf_counter() - t0
        training = {"backend": "rllib", **dataclasses.asdict(settings), "steps_done": steps, "iterations": it,
                    "command": command, "checkpoint": f"checkpoints/iter_{it}", "history": history}
        state = learner_state(algo)
        algo.stop()
        st, js = export_policy(state, settings, out / name, eval_seeds, training=training, wall_time_s=round(wall, 1))
    finally:
        if started:
            ray.shutdown()
    return json.loads(js.read_text()), st.with_suffix("")


def train_from_args(args: Any, command: str | None = None) -> dict[str, Any]:
    """``train`` from the parsed ``quad-formation train-rl --backend rllib`` options (``None`` = default)."""
    names = {"scenario": "scenario", "action_mode": "action_mode", "steps": "total_steps", "seed": "seed",
             "lr": "learning_rate", "log_std_init": "log_std_init", "num_env_runners": "num_env_runners",
             "envs_per_runner": "envs_per_runner",
             "checkpoint_every": "checkpoint_every"}
    given = {f: getattr(args, o) for o, f in names.items() if getattr(args, o, None) is not None}
    if getattr(args, "algorithm", None) not in (None, "ppo"):
        raise ValueError("--backend rllib trains PPO only; drop --algorithm or use --algorithm ppo")
    settings = RllibSettings(**given)
    n_eval = getattr(args, "final_eval_seeds", 10)
    meta, prefix = train(settings, getattr(args, "out", None) or "runs/rllib", getattr(args, "name", None),
                         ray_address=getattr(args, "ray_address", None), command=command,
                         eval_seeds=list(range(n_eval)) if n_eval else None)
    print(f"wrote {prefix}.safetensors and {prefix}.json ({meta['training']['steps_done']} agent-steps, "
          f"{meta['wall_time_s']} s); RLlib checkpoint {prefix.parent / meta['training']['checkpoint']}")
    if "evaluation" in meta:
        print("evaluation on seeds", meta["evaluation"]["seeds"], ":", json.dumps(meta["evaluation"]["metrics"]))
    return meta


__all__ = ["FeatureParallelEnv", "RllibSettings", "build_config", "export_policy", "learner_state", "sb3_state",
           "train", "train_from_args", "RLLIB_EXTRA"]

"""Multi-agent PPO on torchrl: MAPPO and IPPO (``quad-formation train-rl --algo mappo|ippo``).

Both train one actor shared by all quads on each quad's own observation, mapped exactly as
the SB3 PPO's (``agents.rl.ObservationFeatures`` in, ``agents.rl.ActionScaling`` out), on
the same "bounded" training reward as ``agents.lab.sb3_adapter.SwarmVecEnv`` (``1 - cost /
cost_cap``, a quad beyond the cap ends its swarm's episode as terminated, teammates
truncated and bootstrapped), so the three compare on equal terms. They differ in the critic:

- **mappo**: a centralized critic on the env's global state (``parallel_env().state()``:
  every quad's 12 states, reference positions and the fraction of the scenario left),
  torchrl's ``MultiAgentMLP(centralized=True, share_params=True)`` (per quad a row of its 12
  states, its reference and the time left, scaled by ``STATE_SCALE``; the network sees all
  rows) with one output head per quad: quad i's value is head i.
- **ippo**: each quad's critic on its own observation features (shared parameters).

The actor is a Gaussian with a state-independent log std (``MultiAgentMLP`` with shared
parameters, ``AddStateIndependentNormalScale``, ``IndependentNormal``); the env clips its
samples to [-1, 1], as SB3 does. It is the SB3 PPO's policy class, so the trained actor is
written as an SB3 ``ActorCriticPolicy`` state dict in the project's weights format
(``agents.weights_io.save_policy``, ``algorithm: "ppo"``, ``training.algo`` names the
trainer) and ``agents.rl.RLPolicy`` flies it in ``evaluate`` / ``compare`` exactly like the
SB3 policy (the IPPO critic is exported as the value net, the MAPPO one is not: zeros).

Sampling: ``SwarmTorchEnv`` (a torchrl ``EnvBase``) runs M swarms on one
``quad_formation_env.vector_env.SwarmBatch``; torchrl's ``Collector`` (0.15's name of ``SyncDataCollector``) fills
batches of M x ``rollout_steps`` swarm-steps (times N agent-steps), ``GAE`` gives the
advantages, ``ClipPPOLoss`` is optimized by Adam over ``ReplayBuffer`` minibatches
(``SamplerWithoutReplacement``). Step counts are agent-steps (one quad, one control step).

Runs follow ``agents.lab.rl_algorithms`` (the rows ``mappo`` and ``ippo`` are registered at
import, hyperparameters in ``agents/hyperparams/{mappo,ippo}.yml``): ``train_run(spec)`` writes the
run folder (``run.json``, ``curve.csv``, the final weights, ``resume/ckpt_<steps>/`` holding the
networks, Adam's state and torch's generator as safetensors + JSON, never pickle). A run is cut
into segments at its curve points, and every segment starts all swarms on fresh episodes seeded
from ``(seed, segment)``: a run resumed from a checkpoint is bit-identical to one never
interrupted (same thread count).
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from agents.rl import ACTIVATIONS, ActionScaling, ObservationFeatures
from quad_formation_env.observations import OBS_BOUND

from .files import jsonable
from .sb3_adapter import training_reward

ALGOS = ("mappo", "ippo")
TORCHRL_EXTRA = "pip install 'quad-formation[torchrl]'"
GROUP = "quad"
CHECKPOINT_FORMAT = "quad-formation-marl-checkpoint/1"
STATE_SCALE = (10.0, 5.0, 10.0, 5.0, 10.0, 5.0, 0.5, 2.0, 0.5, 2.0, 0.5, 2.0)
"""Divisors of one quad's 12 states ``[x, xdot, y, ydot, z, zdot, phi, phidot, ...]`` in the
MAPPO critic's input [m, m/s, rad, rad/s]; reference positions are divided by 10 m."""


def import_torchrl():
    """``torchrl``, or ``MissingExtraError`` naming the extra."""
    from .executors import MissingExtraError

    try:
        import tensordict  # noqa: F401
        import torchrl
    except ImportError:
        raise MissingExtraError(f"--algo mappo / ippo need torchrl, which is not installed: {TORCHRL_EXTRA}") from None
    return torchrl


@dataclass(frozen=True)
class MARLSettings:
    """Hyperparameters of ``train_run``: the keys of ``agents/hyperparams/{mappo,ippo}.yml`` but the
    budgets (the files hold the defaults; every field is required here)."""

    action_mode: str
    """Env action mode ("translational" or "thrust_torque")."""
    num_swarms: int
    """Swarms simulated together (M)."""
    rollout_steps: int
    """Control steps per swarm per batch: a batch has M * rollout_steps * N agent-steps."""
    n_epochs: int
    """PPO epochs per batch."""
    minibatch_size: int
    """Agent-steps per minibatch (a whole swarm-step, all N quads, at a time)."""
    learning_rate: float
    gamma: float
    """Discount per control step (0.25 s): a horizon of about 8 s."""
    gae_lambda: float
    clip_epsilon: float
    entropy_coeff: float
    critic_coeff: float
    max_grad_norm: float
    net_arch: tuple[int, ...]
    """Hidden layers of the actor."""
    critic_arch: tuple[int, ...]
    """Hidden layers of the critic (for mappo its trunk on the global state)."""
    activation: str
    log_std_init: float
    """Initial log std of the Gaussian (-1: std 0.37 of the [-1, 1] action range)."""
    reward_transform: str
    """As ``SwarmVecEnv``: "bounded", "log" or "linear"."""
    cost_cap: float
    reward_scale: float
    """Multiplies the training reward (keeps value targets near 1)."""

    def __post_init__(self) -> None:
        if self.activation not in ACTIVATIONS:
            raise ValueError(f"unknown activation {self.activation!r}; valid: {sorted(ACTIVATIONS)}")
        if self.reward_transform not in ("linear", "log", "bounded"):
            raise ValueError(f"unknown reward_transform {self.reward_transform!r}; valid: linear, log, bounded")
        if self.action_mode not in ("translational", "thrust_torque"):
            raise ValueError(f"unknown action_mode {self.action_mode!r}; valid: translational, thrust_torque")
        if not (self.cost_cap > 0 and self.learning_rate > 0 and self.reward_scale > 0):
            raise ValueError("cost_cap, learning_rate and reward_scale must be > 0")
        if not all(int(w) >= 1 for w in (*self.net_arch, *self.critic_arch)) or not self.net_arch:
            raise ValueError(f"net_arch and critic_arch must list layer widths >= 1, got {self.net_arch}, "
                             f"{self.critic_arch}")
        for name in ("num_swarms", "rollout_steps", "n_epochs", "minibatch_size"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if not (0.0 < self.gamma <= 1.0 and 0.0 <= self.gae_lambda <= 1.0):
            raise ValueError(f"need 0 < gamma <= 1 and 0 <= gae_lambda <= 1, got {self.gamma}, {self.gae_lambda}")

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> MARLSettings:
        """From a hyperparameter mapping; an unknown key is a ``ValueError`` naming the valid ones."""
        fields = {f.name for f in dataclasses.fields(cls)}
        unknown, missing = sorted(set(values) - fields), sorted(fields - set(values))
        if unknown or missing:
            raise ValueError(f"MAPPO/IPPO hyperparameters: unknown {unknown}, missing {missing}; "
                             f"valid: {sorted(fields)}")
        kw = dict(values)
        for key in ("net_arch", "critic_arch"):
            if key in kw:
                kw[key] = tuple(int(h) for h in kw[key])
        return cls(**kw)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["net_arch"], d["critic_arch"] = list(self.net_arch), list(self.critic_arch)
        return d


def global_state(states: np.ndarray, ref_position: np.ndarray, step_count: np.ndarray, n_steps: int) -> np.ndarray:
    """``(M, N * 15 + 1)`` float32: ``parallel_env().state()`` of M swarms from the core's
    ``states (M, N, 12)``, ``ref_position (M, N, 3)`` and ``step_count (M,)``."""
    m = states.shape[0]
    left = np.maximum(n_steps - step_count, 0)[:, None] / n_steps
    flat = np.concatenate([states.reshape(m, -1), ref_position.reshape(m, -1), left], axis=-1)
    flat = np.nan_to_num(flat, nan=0.0, posinf=OBS_BOUND, neginf=-OBS_BOUND)
    return np.clip(flat, -OBS_BOUND, OBS_BOUND).astype(np.float32)


# ---------------------------------------------------------------- torchrl pieces (torchrl imported lazily)


@functools.cache
def _torch_classes() -> tuple[type, type]:
    import torch
    from tensordict import TensorDict
    from torch import nn
    from torchrl.data import Bounded, Categorical, Composite, Unbounded
    from torchrl.envs import EnvBase
    from torchrl.modules import MultiAgentMLP

    class SwarmTorchEnv(EnvBase):
        """torchrl env over M swarms of N quads (batch ``[M]``, group ``"quad"`` ``[M, N]``).

        Keys: ``("quad", "observation") (M, N, F)`` features, ``("quad", "action") (M, N, A)``
        normalized (clipped to [-1, 1] here), ``("quad", "reward") (M, N, 1)``,
        ``("quad", "own_terminated") (M, N, 1)`` (the quad crashed or passed the cost cap),
        ``"state" (M, S)`` the global state, root ``done`` / ``terminated`` / ``truncated``
        ``(M, 1)``: the swarm's episode ended (any quad terminated, or the scenario's end)."""

        def __init__(self, config, num_swarms: int, settings: MARLSettings) -> None:
            from quad_formation_env.vector_env import SwarmBatch

            super().__init__(batch_size=torch.Size([num_swarms]))
            self.batch = SwarmBatch(config, num_swarms)
            self.public_config = config.public()
            self.features = ObservationFeatures.for_config(self.public_config)
            self.scaling = ActionScaling.for_config(self.public_config)
            self.settings = settings
            m, n = num_swarms, self.batch.n_quads
            self.n_quads = n
            self.pending_seeds: list[int] | None = None
            self.state_dim = n * 15 + 1
            group = Composite(observation=Unbounded((m, n, self.features.size)),
                              own_terminated=Categorical(2, (m, n, 1), dtype=torch.bool), shape=(m, n))
            self.observation_spec = Composite({GROUP: group, "state": Unbounded((m, self.state_dim))}, shape=(m,))
            self.action_spec = Composite(
                {GROUP: Composite(action=Bounded(-1.0, 1.0, (m, n, self.scaling.dim)), shape=(m, n))}, shape=(m,))
            self.reward_spec = Composite({GROUP: Composite(reward=Unbounded((m, n, 1)), shape=(m, n))}, shape=(m,))
            flag = Categorical(2, (m, 1), dtype=torch.bool)
            self.done_spec = Composite(done=flag, terminated=flag.clone(), truncated=flag.clone(), shape=(m,))
            self._obs = np.zeros((m, n, self.features.size), np.float32)
            self._state = np.zeros((m, self.state_dim), np.float32)

        def _out(self, own_term: np.ndarray, reward: np.ndarray | None, term: np.ndarray, trunc: np.ndarray):
            m, n = self._obs.shape[:2]
            group = {"observation": torch.from_numpy(self._obs.copy()),
                     "own_terminated": torch.from_numpy(own_term.reshape(m, n, 1))}
            if reward is not None:
                group["reward"] = torch.from_numpy(reward.reshape(m, n, 1))
            term, trunc = torch.from_numpy(term.reshape(m, 1)), torch.from_numpy(trunc.reshape(m, 1))
            return TensorDict({GROUP: TensorDict(group, batch_size=(m, n)), "state": torch.from_numpy(
                self._state.copy()), "done": term | trunc, "terminated": term, "truncated": trunc}, batch_size=(m,))

        def _refresh(self, out: dict, rows: np.ndarray | None = None) -> None:
            core = self.batch.core
            state = global_state(core.states, out["ref_position"], core.step_count, core.n_steps)
            obs = out["obs"]
            if rows is None:
                self._obs[:] = self.features(obs.reshape(-1, obs.shape[-1])).reshape(self._obs.shape)
                self._state[:] = state
            else:
                self._obs[rows] = self.features(obs[rows])
                self._state[rows] = state[rows]

        def _reset(self, tensordict=None, **kwargs):
            m, n = self._obs.shape[:2]
            mask = np.ones(m, bool)
            if tensordict is not None and "_reset" in tensordict.keys():
                mask = tensordict["_reset"].reshape(m).numpy().copy()
            seeds, self.pending_seeds = self.pending_seeds, None
            out = self.batch.reset(seeds, mask, zero_others=False)
            self._refresh(out, np.flatnonzero(mask))
            zeros = np.zeros(m, bool)
            return self._out(np.zeros((m, n), bool), None, zeros, zeros)

        def _step(self, tensordict):
            s = self.settings
            act = tensordict[GROUP, "action"].detach().numpy()
            out = self.batch.step(self.scaling.to_physical(np.clip(act, -1.0, 1.0)))
            term, trunc = out["terminated"], out["truncated"]
            reward, capped = training_reward(out["rewards"], s.reward_transform, s.cost_cap)
            if capped is not None:
                term = term | (capped & ~trunc)
            reward = (reward * s.reward_scale).astype(np.float32)
            self._refresh(out)
            any_term = term.any(-1)
            ended = any_term | trunc.any(-1)
            return self._out(term, reward, any_term, ended & ~any_term)

        def _set_seed(self, seed: int | None) -> None:
            self.pending_seeds = None if seed is None else [int(seed) + i for i in range(self.batch.num_envs)]

    class CentralCritic(nn.Module):
        """Global state ``(..., N * 15 + 1)`` -> one value per quad ``(..., N, 1)``: each quad's row
        (its 12 states and reference position scaled by ``STATE_SCALE``, the time left) into a
        ``MultiAgentMLP(centralized=True, share_params=True)`` with N outputs, the same for every
        quad (one trunk on the whole state); quad i takes output i."""

        def __init__(self, n_agents: int, arch: Sequence[int], activation: type[nn.Module]) -> None:
            super().__init__()
            self.n = n_agents
            scale = torch.tensor(STATE_SCALE * n_agents + (10.0,) * (3 * n_agents) + (1.0,))
            self.register_buffer("inv_scale", 1.0 / scale)
            self.net = MultiAgentMLP(n_agent_inputs=16, n_agent_outputs=n_agents, n_agents=n_agents, centralized=True,
                                     share_params=True, depth=len(arch), num_cells=list(arch),
                                     activation_class=activation)

        def forward(self, state: torch.Tensor) -> torch.Tensor:
            x = state * self.inv_scale
            n, lead = self.n, state.shape[:-1]
            own = x[..., : 12 * n].reshape(*lead, n, 12)
            ref = x[..., 12 * n: 15 * n].reshape(*lead, n, 3)
            left = x[..., -1:].unsqueeze(-2).expand(*lead, n, 1)
            heads = self.net(torch.cat([own, ref, left], dim=-1))  # (..., N, N): row i = all heads, for quad i
            return torch.diagonal(heads, dim1=-2, dim2=-1).unsqueeze(-1)

    return SwarmTorchEnv, CentralCritic


def _ortho_init(mlp, gain_last: float) -> None:
    """SB3's ``ortho_init``: hidden layers orthogonal with gain sqrt(2), the last with ``gain_last``, biases 0."""
    import torch
    from torch import nn

    net = mlp.get_stateful_net()
    linears = _linears(net)
    with torch.no_grad():
        for k, lin in enumerate(linears):
            nn.init.orthogonal_(lin.weight, gain=gain_last if k == len(linears) - 1 else math.sqrt(2.0))
            lin.bias.zero_()
    mlp.from_stateful_net(net)


def _linears(net) -> list:
    from torch import nn

    return [m for m in net.modules() if isinstance(m, nn.Linear)]


def build_modules(algo: str, env, settings: MARLSettings):
    """``(actor, critic)``: torchrl modules of ``algo`` on ``env`` (a ``SwarmTorchEnv``)."""
    from tensordict.nn import AddStateIndependentNormalScale, TensorDictModule
    from torch import nn
    from torchrl.modules import IndependentNormal, MultiAgentMLP, ProbabilisticActor

    _, central_critic = _torch_classes()
    act_cls = ACTIVATIONS[settings.activation]
    n, feats, act_dim = env.n_quads, env.features.size, env.scaling.dim
    mean = MultiAgentMLP(n_agent_inputs=feats, n_agent_outputs=act_dim, n_agents=n, centralized=False,
                         share_params=True, depth=len(settings.net_arch), num_cells=list(settings.net_arch),
                         activation_class=act_cls)
    _ortho_init(mean, 0.01)
    net = nn.Sequential(mean, AddStateIndependentNormalScale(act_dim, init_value=settings.log_std_init))
    actor = ProbabilisticActor(
        TensorDictModule(net, in_keys=[(GROUP, "observation")], out_keys=[(GROUP, "loc"), (GROUP, "scale")]),
        in_keys=[(GROUP, "loc"), (GROUP, "scale")], out_keys=[(GROUP, "action")], distribution_class=IndependentNormal,
        return_log_prob=True, log_prob_key=(GROUP, "action_log_prob"))
    if algo == "mappo":
        value = central_critic(n, settings.critic_arch, act_cls)
        _ortho_init(value.net, 1.0)
        critic = TensorDictModule(value, in_keys=["state"], out_keys=[(GROUP, "state_value")])
    else:
        value = MultiAgentMLP(n_agent_inputs=feats, n_agent_outputs=1, n_agents=n, centralized=False,
                              share_params=True, depth=len(settings.critic_arch), num_cells=list(settings.critic_arch),
                              activation_class=act_cls)
        _ortho_init(value, 1.0)
        critic = TensorDictModule(value, in_keys=[(GROUP, "observation")], out_keys=[(GROUP, "state_value")])
    return actor, critic


def _ppo_loss(actor, critic, settings: MARLSettings):
    from torchrl.objectives import ClipPPOLoss, ValueEstimators

    loss = ClipPPOLoss(actor_network=actor, critic_network=critic, clip_epsilon=settings.clip_epsilon,
                       entropy_bonus=settings.entropy_coeff > 0, entropy_coeff=settings.entropy_coeff,
                       critic_coeff=settings.critic_coeff, loss_critic_type="l2", normalize_advantage=True,
                       normalize_advantage_exclude_dims=(-1,))  # (-1,): the size-1 value axis, i.e. over all quads
    loss.set_keys(reward=(GROUP, "reward"), action=(GROUP, "action"), sample_log_prob=(GROUP, "action_log_prob"),
                  value=(GROUP, "state_value"), done=(GROUP, "done"), terminated=(GROUP, "terminated"))
    loss.make_value_estimator(ValueEstimators.GAE, gamma=settings.gamma, lmbda=settings.gae_lambda)
    return loss


# ---------------------------------------------------------------- export to the project's weights format


def sb3_policy(actor, critic, algo: str, settings: MARLSettings, features_size: int, act_dim: int):
    """``(SB3 ActorCriticPolicy, net_arch)`` holding the trained actor (and the IPPO critic as its value net)."""
    import torch

    from agents.rl import build_policy

    arch = {"pi": list(settings.net_arch), "vf": list(settings.critic_arch if algo == "ippo" else settings.net_arch)}
    meta = {"algorithm": "ppo", "network": {"net_arch": arch, "activation": settings.activation},
            "observation": {"features": {"size": features_size}}, "action": {"dim": act_dim}}
    with torch.random.fork_rng(devices=[]):  # SB3's init must not move the training's generator
        policy = build_policy(meta)
    net = actor.module[0].module  # TensorDictModule -> Sequential(MultiAgentMLP, AddStateIndependentNormalScale)
    state = {"log_std": net[1].state_independent_scale}
    nets = [("policy_net", "action_net", _linears(net[0].get_stateful_net()))]
    if algo == "ippo":
        nets.append(("value_net", "value_net", _linears(critic.module.get_stateful_net())))
    for trunk, head, linears in nets:
        for i, lin in enumerate(linears):
            name = f"mlp_extractor.{trunk}.{2 * i}" if i < len(linears) - 1 else head
            state[f"{name}.weight"], state[f"{name}.bias"] = lin.weight, lin.bias
    for key, tensor in policy.state_dict().items():  # the MAPPO critic is not exported: zeros
        state.setdefault(key, torch.zeros_like(tensor))
    policy.load_state_dict({k: v.detach().clone().float() for k, v in state.items()}, strict=True)
    policy.set_training_mode(False)
    return policy, arch


def export_policy(env, actor, critic, algo: str, settings: MARLSettings, **extra: Any) -> tuple[Any, dict[str, Any]]:
    """``(SB3 policy, metadata)`` of the current actor (``agents.weights_io.save_policy`` writes them)."""
    from agents.rl import policy_metadata

    policy, arch = sb3_policy(actor, critic, algo, settings, env.features.size, env.scaling.dim)
    meta = policy_metadata("ppo", policy, env.features, env.scaling, env.public_config, arch, settings.activation,
                           **extra)
    return policy, meta


# ---------------------------------------------------------------- checkpoints (safetensors + JSON)


def _write_state(d: Path, loss, optim) -> None:
    """Networks, Adam's state and torch's generator into ``d/model.{safetensors,json}``."""
    import torch

    from agents.weights_io import write_weights

    opt = optim.state_dict()
    tensors = {f"model.{k}": v for k, v in loss.state_dict().items() if isinstance(v, torch.Tensor)}
    for idx, st in opt["state"].items():
        tensors.update({f"optim.{idx}.{k}": torch.as_tensor(v) for k, v in st.items()})
    tensors["torch_rng"] = torch.get_rng_state()
    write_weights(d / "model", {k: v.detach().clone().contiguous() for k, v in tensors.items()},
                  {"format": CHECKPOINT_FORMAT, "param_groups": jsonable(opt["param_groups"])}, hash_key="sha256")


def _read_state(d: Path, loss, optim) -> None:
    """The inverse of ``_write_state`` (``ValueError`` for a corrupt or foreign file)."""
    import torch

    from agents.weights_io import read_json, read_tensors

    meta = read_json(d / "model.json")
    if meta.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{d / 'model.json'} is not a {CHECKPOINT_FORMAT} checkpoint")
    tensors = read_tensors(d / "model.safetensors", meta.get("sha256"), "model.json")
    loss.load_state_dict({k[6:]: v for k, v in tensors.items() if k.startswith("model.")}, strict=True)
    state: dict[int, dict[str, Any]] = {}
    for key, v in tensors.items():
        if key.startswith("optim."):
            _, idx, name = key.split(".", 2)
            state.setdefault(int(idx), {})[name] = v
    optim.load_state_dict({"state": state, "param_groups": meta["param_groups"]})
    torch.set_rng_state(tensors["torch_rng"])


# ---------------------------------------------------------------- training


def segment_seeds(seed: int, segment: int, num_swarms: int) -> list[int]:
    """Env seeds of a segment's swarms: independent streams of ``(seed, segment)``."""
    return [int(s) >> 1 for s in np.random.SeedSequence([int(seed), int(segment)]).generate_state(num_swarms)]


def settings_of(spec) -> MARLSettings:
    """The ``MARLSettings`` of a ``RunSpec``'s hyperparameters (the budget keys left out)."""
    from .rl_algorithms import BUDGET_KEYS

    return MARLSettings.from_dict({k: v for k, v in spec.hyperparams.items() if k not in BUDGET_KEYS})


def check_spec(spec) -> None:
    """``ValueError`` (one line) for a run that cannot start: bad hyperparameters or a budget below one
    batch (``num_swarms * rollout_steps * 5`` agent-steps) or one curve evaluation."""
    if spec.algo not in ALGOS:
        raise ValueError(f"{spec.algo} is not a torchrl row ({', '.join(ALGOS)})")
    s = settings_of(spec)
    batch = s.num_swarms * s.rollout_steps * 5
    if spec.total_steps < batch:
        raise ValueError(f"--steps {spec.total_steps} is less than one {spec.algo} batch ({batch} agent-steps: "
                         f"num_swarms * rollout_steps * 5 quads)")
    if spec.eval_every and spec.total_steps < spec.eval_every:
        raise ValueError(f"--steps {spec.total_steps} is too small for one evaluation (every {spec.eval_every} "
                         f"agent-steps); give more steps or a smaller eval_every")


def train_run(spec, log=print) -> dict[str, Any]:
    """Train ``spec`` (``algo`` "mappo" or "ippo", an ``agents.lab.rl_algorithms.RunSpec``) into its
    run folder, resuming from the newest checkpoint there (``spec.resume``); returns the finished
    ``run.json``. A run is cut into segments at its curve points; each segment starts every swarm on
    a fresh episode seeded from ``(seed, segment)``, so a resumed run is bit-identical to one never
    interrupted (same threads)."""
    import torch
    from torchrl.collectors import Collector
    from torchrl.data import LazyTensorStorage, ReplayBuffer
    from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement

    from agents.weights_io import save_policy
    from quad_formation_env.vector_env import make_env_config

    from .rl_algorithms import Clock, LearningCurve, RunFolder, curve_row, evaluate_policy

    import_torchrl()
    check_spec(spec)
    logging.getLogger("torchrl").setLevel(logging.WARNING)
    algo, s = spec.algo, settings_of(spec)
    torch.set_num_threads(max(1, int(spec.threads)))
    torch.manual_seed(spec.seed)
    folder = RunFolder(spec.out)
    folder.start(spec)
    env_cls, _ = _torch_classes()
    env = env_cls(make_env_config(spec.scenario, action_mode=s.action_mode), s.num_swarms, s)
    n = env.n_quads
    swarm_steps = s.num_swarms * s.rollout_steps
    batch_steps = swarm_steps * n
    rows = max(1, s.minibatch_size // n)
    actor, critic = build_modules(algo, env, s)
    loss = _ppo_loss(actor, critic, s)
    optim = torch.optim.Adam(loss.parameters(), lr=s.learning_rate)
    buffer = ReplayBuffer(storage=LazyTensorStorage(swarm_steps), sampler=SamplerWithoutReplacement(), batch_size=rows)
    curve = LearningCurve(folder.curve_csv, spec.curve_seeds)
    steps, evals = 0, 0
    ckpt = folder.latest_checkpoint() if spec.resume else None
    if ckpt is not None:
        d, state = ckpt
        _read_state(d, loss, optim)
        steps, evals = int(state["agent_steps"]), int(state["evals"])
        clock = Clock(float(state["cpu_seconds"]), float(state["wall_seconds"]))
        curve.keep_until(steps)
        log(f"{algo} seed {spec.seed}: resumed from the checkpoint at {steps} agent-steps ({folder.path})")
    else:
        curve.path.unlink(missing_ok=True)
        clock = Clock()
    hp = dict(spec.hyperparams)

    def export(**extra: Any):
        training = {"backend": "torchrl", "algo": algo, "scenario": spec.scenario, "seed": spec.seed,
                    "total_steps": spec.total_steps, "steps_done": steps, "hyperparams": hp, "command": spec.command}
        return export_policy(env, actor, critic, algo, s, training=training, **extra)

    def fly(seeds: Sequence[int]) -> dict[str, Any]:
        from agents.rl import RLPolicy

        policy, meta = export()
        return evaluate_policy(lambda cfg: RLPolicy.from_network(cfg, policy, meta), spec.scenario, seeds,
                               {"action_mode": s.action_mode})

    def checkpoint() -> None:
        with clock.paused():
            folder.commit_checkpoint(steps, lambda d: _write_state(d, loss, optim), {
                "agent_steps": steps, "rl_steps": steps, "evals": evals, "cpu_seconds": clock.cpu,
                "wall_seconds": clock.wall})

    def evaluate_now() -> None:
        nonlocal evals
        with clock.paused():
            row = curve_row(steps, steps, clock, fly(spec.curve_seeds))
            curve.append(row)
            evals += 1
            if spec.progress:
                log(f"[curve @ {steps} agent-steps] IAE {row['iae_mean']:.4g}, violations {row['violations']:.4g}, "
                    f"crashes {row['crashes']:.3g}")
        if spec.checkpoint_evals and evals % spec.checkpoint_evals == 0:
            checkpoint()

    if spec.eval_every and ckpt is None:
        evaluate_now()  # the curve's first point: the untrained policy
    n_mb = math.ceil(swarm_steps / rows)
    while steps < spec.total_steps:
        segment_end = spec.total_steps
        if spec.eval_every:
            segment_end = min(segment_end, (steps // spec.eval_every + 1) * spec.eval_every)
        batches = math.ceil((segment_end - steps) / batch_steps)
        env.pending_seeds = segment_seeds(spec.seed, evals, s.num_swarms)
        collector = Collector(env, actor, frames_per_batch=swarm_steps, total_frames=batches * swarm_steps,
                              auto_register_policy_transforms=False)
        for batch in collector:
            m, t = batch.batch_size
            nxt = batch["next"]
            nxt.set((GROUP, "done"), nxt["done"].unsqueeze(-1).expand(m, t, n, 1).clone())
            nxt.set((GROUP, "terminated"), nxt[GROUP, "own_terminated"])
            with torch.no_grad():
                loss.value_estimator(batch, params=loss.critic_network_params,
                                     target_params=loss.target_critic_network_params)
            buffer.empty()
            buffer.extend(batch.reshape(-1))
            for _ in range(s.n_epochs * n_mb):
                terms = loss(buffer.sample())
                total = terms["loss_objective"] + terms["loss_critic"] + terms.get("loss_entropy", 0.0)
                optim.zero_grad()
                total.backward()
                torch.nn.utils.clip_grad_norm_(loss.parameters(), s.max_grad_norm)
                optim.step()
            collector.update_policy_weights_()
            steps += batch_steps
            if spec.progress and (steps // batch_steps) % 20 == 0:
                log(f"{algo}: {steps} agent-steps, training reward "
                    f"{batch['next', GROUP, 'reward'].mean().item() / s.reward_scale:.3f} per quad-step, critic loss "
                    f"{terms['loss_critic'].item():.3g}, {clock.cpu:.0f} CPU-s")
        collector.shutdown()
        if spec.eval_every and steps >= segment_end and segment_end % spec.eval_every == 0:
            evaluate_now()
    if spec.checkpoint_evals and (ckpt is None or steps > int(ckpt[1]["agent_steps"])):
        checkpoint()  # a kill during the final evaluation does not retrain
    extra: dict[str, Any] = {"wall_time_s": round(clock.wall, 1), "cpu_time_s": round(clock.cpu, 1)}
    final = fly(spec.final_seeds) if spec.final_seeds else None
    if final is not None:
        extra["evaluation"] = {"scenario": spec.scenario, "seeds": list(spec.final_seeds), "metrics": final["summary"]}
    policy, meta = export(**extra)
    save_policy(policy, folder.path / spec.name, meta)
    data = {**(folder.read() or {}), "status": "done", "weights": spec.name, "algo": algo, "seed": spec.seed,
            "scenario": spec.scenario, "agent_steps": steps, "rl_steps": steps, "pretrain_steps": 0,
            "cpu_seconds": round(clock.cpu, 3), "wall_seconds": round(clock.wall, 3), "evaluations": evals,
            "final": None if final is None else {k: final[k] for k in ("seeds", "iae", "violations", "crashes",
                                                                       "summary")}}
    folder.write(data)
    return data


def _register() -> None:
    from .rl_algorithms import ALGORITHMS, register_algorithm

    for algo, summary in (("mappo", "torchrl MAPPO: shared actor, centralized critic on the global state"),
                          ("ippo", "torchrl IPPO: shared actor, each quad's critic on its own observation")):
        if algo not in ALGORITHMS:
            register_algorithm(algo, "agents.lab.marl_training:train_run", f"{algo}.yml", summary=summary,
                               requires=("torchrl", "tensordict"), extra="torchrl",
                               check="agents.lab.marl_training:check_spec")


_register()

__all__ = ["ALGOS", "MARLSettings", "TORCHRL_EXTRA", "check_spec", "global_state", "import_torchrl", "train_run"]

"""Training of the shared RL policy with stable-baselines3 (PPO, A2C, SAC, TD3; TQC from sb3-contrib),
``quad-formation train-rl --algo NAME``.

``train_run(spec)`` trains one ``agents.lab.rl_algorithms.RunSpec`` on the project's adapter
``agents.lab.sb3_adapter.SwarmVecEnv`` (each quad of each swarm one slot, one policy shared by all
quads), with the hyperparameters of ``agents/hyperparams/<algo>.yml`` (loaded and checked by
``agents.lab.rl_algorithms.load_hyperparams``; ``check_hyperparams`` adds the SB3 checks). Keys the
project reads itself (``PROJECT_KEYS``): the budgets, the training env (``num_swarms``,
``action_mode`` -- ``translational`` ``[U1, u_x, u_y]`` with the built-in attitude loop by default,
``reward_transform``, ``cost_cap``, ``normalize_reward``), the network (``net_arch``, ``activation``,
``log_std_init``, ``n_critics``, ``n_quantiles``), the warm start (``pretrain_steps``, on-policy rows)
and TD3's ``action_noise_std``; every other key is a keyword of the SB3 class. Observations are
``agents.rl.ObservationFeatures``, actions ``agents.rl.ActionScaling`` (desired accelerations in the
translational mode), the "bounded" training reward ``1 - cost / cost_cap`` with early termination
beyond the cap, scaled by SB3's running return std (``VecNormalize(norm_obs=False)``). Step counts
are agent-steps (one quad, one control step).

The run folder (``agents.lab.rl_algorithms.RunFolder``): the final weights ``<name>.safetensors`` +
``<name>.json`` (``agents.weights_io.save_policy``, with the final evaluation on seeds 0-9),
``run.json``, ``curve.csv`` (every ``eval_every`` agent-steps the current policy flies the curve
seeds 10-19 through the harness; also at step 0), TensorBoard logs in ``tb/`` when ``tensorboard``
is installed (extra ``rl``), resume checkpoints in ``resume/`` every ``checkpoint_evals`` curve
points and at the end of training (SB3 model zip with the optimizer state, the replay buffer of
the off-policy rows, the ``VecNormalize`` statistics; removed when the run has finished),
weights snapshots in ``checkpoints/`` every ``snapshot_every`` agent-steps.

The recipe (PPO): the bounded reward makes PPO learn, and the warm start (behaviour cloning of a PD
law, ``pretrain_actor``) saves the first ~1M steps (the evidence: Design notes, docs/design.md). The
shipped policy ``agents/weights/ppo_paper.json`` holds its command and metrics (6M agent-steps,
``ppo.yml``'s ``paper`` block); its scores: the Results page (docs/results.md).
"""

from __future__ import annotations

import importlib.util
import inspect
import json
import shutil
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.callbacks import BaseCallback
from torch import nn

from agents.rl import ACTIVATIONS, RLPolicy, policy_metadata
from agents.weights_io import save_policy
from quad_formation_env.config import ActionMode, PublicConfig

from .rl_algorithms import (
    ALGORITHMS,
    CURVE_SEEDS,
    Clock,
    HyperparamError,
    LearningCurve,
    RunFolder,
    RunSpec,
    curve_row,
    evaluate_policy,
    get_algorithm,
    load_hyperparams,
    parse_overrides,
)
from .sb3_adapter import REWARD_TRANSFORMS, ProgressBarCallback, SwarmVecEnv

SB3_ALGORITHMS = ("ppo", "a2c", "sac", "td3", "tqc")
"""The rows ``train_run`` trains."""
ON_POLICY = ("ppo", "a2c")
PROJECT_KEYS = ("n_timesteps", "benchmark_steps", "eval_every", "num_swarms", "action_mode", "reward_transform",
                "cost_cap", "normalize_reward", "net_arch", "activation", "log_std_init", "pretrain_steps",
                "action_noise_std", "n_critics", "n_quantiles")
"""Hyperparameters read by the project; the others are keywords of the SB3 class."""


def sb3_class(algo: str) -> type:
    """The SB3 (or sb3-contrib) algorithm class of a row."""
    if algo == "tqc":
        from sb3_contrib import TQC

        return TQC
    import stable_baselines3 as sb3

    return {"ppo": sb3.PPO, "a2c": sb3.A2C, "sac": sb3.SAC, "td3": sb3.TD3}[algo]


def check_hyperparams(algo: str, hp: Mapping[str, Any]) -> None:
    """``HyperparamError`` (one line) for values the file's types allow but the run cannot take: a
    bad name (activation, action mode, reward transform), a non-positive size, a key that is
    neither the project's nor a keyword of the SB3 class."""
    if algo not in SB3_ALGORITHMS:
        raise HyperparamError(f"{algo} is not a stable-baselines3 row ({', '.join(SB3_ALGORITHMS)})")
    where = f"{algo} hyperparameters"
    if hp.get("activation", "tanh") not in ACTIVATIONS:
        raise HyperparamError(f"{where}: unknown activation {hp['activation']!r}; valid: {', '.join(ACTIVATIONS)}")
    if hp.get("reward_transform", "bounded") not in REWARD_TRANSFORMS:
        raise HyperparamError(f"{where}: unknown reward_transform {hp['reward_transform']!r}; valid: "
                              f"{', '.join(REWARD_TRANSFORMS)}")
    modes = [m.value for m in ActionMode]
    if hp.get("action_mode", "translational") not in modes:
        raise HyperparamError(f"{where}: unknown action_mode {hp['action_mode']!r}; valid: {', '.join(modes)}")
    for key in ("num_swarms", "batch_size", "n_steps", "n_epochs", "buffer_size", "gradient_steps", "train_freq",
                "n_critics", "n_quantiles"):
        if key in hp and hp[key] < 1:
            raise HyperparamError(f"{where}: {key} must be >= 1, got {hp[key]}")
    if not all(isinstance(w, int) and w >= 1 for w in hp.get("net_arch", [1])):
        raise HyperparamError(f"{where}: net_arch must list layer widths >= 1, got {hp['net_arch']}")
    for key in ("cost_cap", "learning_rate"):
        if key in hp and not hp[key] > 0:
            raise HyperparamError(f"{where}: {key} must be > 0, got {hp[key]}")
    if hp.get("pretrain_steps", 0) < 0:
        raise HyperparamError(f"{where}: pretrain_steps must be >= 0, got {hp['pretrain_steps']}")
    if importlib.util.find_spec("sb3_contrib" if algo == "tqc" else "stable_baselines3") is None:
        return  # the missing library is reported by the table row
    accepted = set(inspect.signature(sb3_class(algo).__init__).parameters)
    unknown = [k for k in hp if k not in PROJECT_KEYS and k not in accepted]
    if unknown:
        raise HyperparamError(f"{where}: {', '.join(unknown)} is neither a project key nor a keyword of "
                              f"{sb3_class(algo).__name__}")


def check_spec(spec: RunSpec) -> None:
    """``ValueError`` (one line) for a run that cannot start: bad hyperparameters (``check_hyperparams``)
    or a budget too small for one vector step or one curve evaluation."""
    check_hyperparams(spec.algo, spec.hyperparams)
    slots = int(spec.hyperparams["num_swarms"]) * 5
    if spec.total_steps < slots:
        raise ValueError(f"--steps {spec.total_steps} is less than one vector step ({slots} agent-steps)")
    if spec.eval_every and spec.total_steps < spec.eval_every:
        raise ValueError(f"--steps {spec.total_steps} is too small for one evaluation (every {spec.eval_every} "
                         f"agent-steps); give more steps or a smaller eval_every")


def _number(value: Any) -> Any:
    """``"0.1"`` -> 0.1 (an ent_coef written as text); other values unchanged."""
    if isinstance(value, str):
        try:
            return float(value)
        except ValueError:
            return value
    return value


def build_model(algo: str, hp: Mapping[str, Any], venv: Any, seed: int, tensorboard_log: str | None):
    """``(model, net_arch of the metadata)``: the SB3 model of a row with hyperparameters ``hp``."""
    arch = list(hp["net_arch"])
    act_fn = ACTIVATIONS[hp["activation"]]
    kwargs = {k: _number(v) for k, v in hp.items() if k not in PROJECT_KEYS}
    common = {"seed": seed, "tensorboard_log": tensorboard_log, "device": "cpu", "verbose": 0}
    cls = sb3_class(algo)
    if algo in ON_POLICY:
        pk = {"net_arch": {"pi": arch, "vf": arch}, "activation_fn": act_fn, "log_std_init": hp["log_std_init"]}
        return cls("MlpPolicy", venv, policy_kwargs=pk, **kwargs, **common), metadata_arch(algo, hp)
    pk = {"net_arch": arch, "activation_fn": act_fn}
    if "n_critics" in hp:
        pk["n_critics"] = hp["n_critics"]
    if "n_quantiles" in hp:
        pk["n_quantiles"] = hp["n_quantiles"]
    if algo == "td3":
        from stable_baselines3.common.noise import NormalActionNoise

        dim = venv.action_space.shape[0]
        kwargs["action_noise"] = NormalActionNoise(np.zeros(dim), float(hp["action_noise_std"]) * np.ones(dim))
    return cls("MlpPolicy", venv, policy_kwargs=pk, **kwargs, **common), arch


class CurveCallback(BaseCallback):
    """Calls ``fn(model)`` whenever ``num_timesteps`` passes the next multiple of ``every`` agent-steps."""

    def __init__(self, every: int, fn: Callable[[Any], None]) -> None:
        super().__init__()
        self.every, self.fn = int(every), fn
        self._next = 0

    def _on_training_start(self) -> None:
        self._next = (self.model.num_timesteps // self.every + 1) * self.every

    def _on_step(self) -> bool:
        if self.num_timesteps >= self._next:
            self._next = (self.num_timesteps // self.every + 1) * self.every
            self.fn(self.model)
        return True


def train_run(spec: RunSpec, log: Callable[[str], None] = print) -> dict[str, Any]:
    """Train ``spec`` (an SB3 row) into its run folder, resuming from the newest checkpoint there
    (``spec.resume``); returns the finished ``run.json`` (see ``agents.lab.rl_algorithms``)."""
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    check_spec(spec)
    torch.set_num_threads(max(1, int(spec.threads)))
    algo, hp = spec.algo, dict(spec.hyperparams)
    folder = RunFolder(spec.out)
    folder.start(spec)
    out = folder.path
    env = SwarmVecEnv(hp["num_swarms"], spec.scenario, action_mode=hp["action_mode"],
                      reward_transform=hp["reward_transform"], cost_cap=hp["cost_cap"])
    tb = str(out / "tb") if importlib.util.find_spec("tensorboard") is not None else None
    curve = LearningCurve(folder.curve_csv, spec.curve_seeds)
    ckpt = folder.latest_checkpoint() if spec.resume else None
    if ckpt is not None:
        d, state = ckpt
        venv = VecMonitor(env)
        if (d / "vecnormalize.pkl").is_file():
            venv = VecNormalize.load(str(d / "vecnormalize.pkl"), venv)
        model = sb3_class(algo).load(str(d / "model.zip"), env=venv, device="cpu", tensorboard_log=tb)
        if (d / "replay_buffer.pkl").is_file():
            model.load_replay_buffer(str(d / "replay_buffer.pkl"))
        model._last_obs = None  # the env starts fresh episodes: SB3 resets it at learn()
        env.seed(spec.seed + 1 + int(model.num_timesteps))
        arch = metadata_arch(algo, hp)
        pretrained, evals = int(state["pretrain_steps"]), int(state["evals"])
        clock = Clock(float(state["cpu_seconds"]), float(state["wall_seconds"]))
        curve.keep_until(int(state["agent_steps"]))
        log(f"{algo} seed {spec.seed}: resumed from the checkpoint at {state['agent_steps']} agent-steps ({out})")
    else:
        curve.path.unlink(missing_ok=True)
        venv = VecMonitor(env)
        if hp["normalize_reward"]:
            venv = VecNormalize(venv, norm_obs=False, norm_reward=True, gamma=hp["gamma"])
        clock = Clock()
        model, arch = build_model(algo, hp, venv, spec.seed, tb)
        pretrained, evals = 0, 0
        if hp.get("pretrain_steps"):
            loss = pretrain_actor(model, env, hp["pretrain_steps"])
            pretrained = max(1, hp["pretrain_steps"] // env.num_envs) * env.num_envs
            log(f"{algo} seed {spec.seed}: actor warm start, {pretrained} agent-steps of the PD teacher, "
                f"MSE {loss:.2e}")
            env.seed(spec.seed)
            model._last_obs = None
    venv_norm = venv if isinstance(venv, VecNormalize) else None
    sessions = [*((folder.read() or {}).get("sessions", []) if ckpt is not None else []),
                pretrained + int(model.num_timesteps) if ckpt is not None else 0]
    folder.write({**(folder.read() or {}), "sessions": sessions})

    def meta_now(**extra: Any) -> dict[str, Any]:
        training = {"algorithm": algo, "scenario": spec.scenario, "seed": spec.seed, "total_steps": spec.total_steps,
                    "steps_done": int(model.num_timesteps), "pretrain_steps_done": pretrained,
                    "hyperparams": hp, "command": spec.command}
        meta = policy_metadata(algo, model.policy, env.features, env.scaling, env.public_config, arch,
                               hp["activation"], training=training, **extra)
        if "n_quantiles" in hp:
            meta["network"]["n_quantiles"] = int(hp["n_quantiles"])
        return meta

    def factory(public_config: PublicConfig) -> RLPolicy:
        return RLPolicy.from_network(public_config, model.policy, meta_now())

    last_checkpoint = [pretrained + int(model.num_timesteps) if ckpt is not None else -1]

    def checkpoint() -> None:
        steps = pretrained + int(model.num_timesteps)
        if steps == last_checkpoint[0]:
            return
        last_checkpoint[0] = steps

        def write(d: Path) -> None:
            model.save(str(d / "model.zip"))
            if algo not in ON_POLICY:
                model.save_replay_buffer(str(d / "replay_buffer.pkl"))
            if venv_norm is not None:
                venv_norm.save(str(d / "vecnormalize.pkl"))

        with clock.paused():
            folder.commit_checkpoint(pretrained + int(model.num_timesteps), write, {
                "rl_steps": int(model.num_timesteps), "agent_steps": pretrained + int(model.num_timesteps),
                "pretrain_steps": pretrained, "cpu_seconds": clock.cpu, "wall_seconds": clock.wall,
                "evals": evals})

    def evaluate_now(mdl: Any) -> None:
        nonlocal evals
        with clock.paused():
            point = evaluate_policy(factory, spec.scenario, spec.curve_seeds, {"action_mode": hp["action_mode"]})
            row = curve_row(pretrained + int(mdl.num_timesteps), int(mdl.num_timesteps), clock, point)
            curve.append(row)
            evals += 1
            if getattr(mdl, "_logger", None) is not None:
                for key in ("iae_mean", "violations", "crashes"):
                    mdl.logger.record(f"curve/{key}", row[key])
            if spec.progress:
                print(f"[curve @ {row['agent_steps']} agent-steps] IAE {row['iae_mean']:.4g}, violations "
                      f"{row['violations']:.4g}, crashes {row['crashes']:.3g}", flush=True)
        if spec.checkpoint_evals and evals % spec.checkpoint_evals == 0 and mdl.num_timesteps > 0:
            checkpoint()

    callbacks: list[BaseCallback] = []
    if spec.progress:
        callbacks.append(ProgressBarCallback(spec.total_steps, f"{algo} {spec.scenario}"))
    if spec.eval_every:
        if ckpt is None:
            evaluate_now(model)  # the curve's first point: the initial (or warm-started) policy
        callbacks.append(CurveCallback(spec.eval_every, evaluate_now))
    if spec.snapshot_every:
        def snapshot(mdl: Any) -> None:
            with clock.paused():
                save_policy(mdl.policy, out / "checkpoints" / f"{spec.name}_{mdl.num_timesteps}", meta_now())

        callbacks.append(CurveCallback(spec.snapshot_every, snapshot))
    remaining = spec.total_steps - int(model.num_timesteps)
    if remaining > 0:
        model.learn(remaining, callback=callbacks, tb_log_name=spec.name, reset_num_timesteps=ckpt is None)
        if spec.checkpoint_evals:
            checkpoint()  # a kill during the final evaluation does not retrain
    extra: dict[str, Any] = {"wall_time_s": round(clock.wall, 1), "cpu_time_s": round(clock.cpu, 1)}
    final = None
    if spec.final_seeds:
        final = evaluate_policy(factory, spec.scenario, spec.final_seeds, {"action_mode": hp["action_mode"]})
        extra["evaluation"] = {"scenario": spec.scenario, "seeds": list(spec.final_seeds),
                               "metrics": final["summary"]}
    meta = meta_now(**extra)
    save_policy(model.policy, out / spec.name, meta)
    data = {**(folder.read() or {}), "status": "done", "weights": spec.name, "algo": algo, "seed": spec.seed,
            "scenario": spec.scenario, "agent_steps": pretrained + int(model.num_timesteps),
            "rl_steps": int(model.num_timesteps), "pretrain_steps": pretrained, "cpu_seconds": round(clock.cpu, 3),
            "wall_seconds": round(clock.wall, 3), "evaluations": evals, "sessions": sessions,
            "final": None if final is None else {k: final[k] for k in ("seeds", "iae", "violations", "crashes",
                                                                       "summary")}}
    folder.write(data)
    shutil.rmtree(folder.resume_dir, ignore_errors=True)  # a finished run is never resumed
    return data


def metadata_arch(algo: str, hp: Mapping[str, Any]) -> dict[str, list[int]] | list[int]:
    """The ``net_arch`` of the weights metadata: ``{"pi", "vf"}`` for the on-policy rows, a list otherwise."""
    arch = list(hp["net_arch"])
    return {"pi": arch, "vf": arch} if algo in ON_POLICY else arch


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

CLI_HYPERPARAMS = {"action_mode": "action_mode", "swarms": "num_swarms", "pretrain_steps": "pretrain_steps",
                   "lr": "learning_rate", "log_std_init": "log_std_init", "eval_every": "eval_every"}
"""train-rl shorthand options -> the hyperparameter they set (``--hyperparams`` wins over them)."""


def spec_from_args(args: Any, command: str | None = None) -> RunSpec:
    """The ``RunSpec`` of the parsed ``quad-formation train-rl`` options (``agents.cli.rl``); ``ValueError``
    (one line) for an unknown algorithm, a bad hyperparameter (file or ``--hyperparams``) or budget."""
    algo = getattr(args, "algo", None) or "ppo"
    row = get_algorithm(algo)
    scenario = getattr(args, "scenario", None) or "paper"
    overrides = {key: getattr(args, opt) for opt, key in CLI_HYPERPARAMS.items()
                 if getattr(args, opt, None) is not None}
    overrides.update(parse_overrides(getattr(args, "hyperparams", None) or []))
    hp = load_hyperparams(algo, scenario, overrides, getattr(args, "hyperparams_file", None))
    n_eval = getattr(args, "final_eval_seeds", 10)
    spec = RunSpec(algo=algo, out=str(getattr(args, "out", None) or "runs/rl"), scenario=scenario,
                   seed=int(getattr(args, "seed", None) or 0),
                   total_steps=int(getattr(args, "steps", None) or hp["n_timesteps"]), hyperparams=hp,
                   eval_every=int(hp["eval_every"]), final_seeds=tuple(range(n_eval)) if n_eval else (),
                   curve_seeds=tuple(getattr(args, "curve_seeds", None) or CURVE_SEEDS),
                   checkpoint_evals=int(getattr(args, "checkpoint_evals", 2)),
                   name=getattr(args, "name", None) or f"{algo}_{scenario}", command=command,
                   progress=not getattr(args, "quiet", False), threads=int(getattr(args, "threads", None) or 1),
                   resume=bool(getattr(args, "resume", True)),
                   snapshot_every=int(getattr(args, "checkpoint_every", None) or 0))
    both = sorted(set(spec.curve_seeds) & set(spec.final_seeds))
    if both and spec.eval_every:
        raise ValueError(f"--curve-seeds overlap the final evaluation's seeds in {both}; keep them apart")
    row.check_spec(spec)
    return spec


def train_from_args(args: Any, command: str | None = None, spec: RunSpec | None = None) -> dict[str, Any]:
    """Run ``quad-formation train-rl`` (sb3 backend) from its parsed options (or the ``spec`` already
    made of them); returns the ``run.json``."""
    from .rl_algorithms import run_training

    spec = spec or spec_from_args(args, command)
    hp_text = ", ".join(f"{k}={v}" for k, v in spec.hyperparams.items())
    print(f"{spec.algo} on {spec.scenario}, seed {spec.seed}, {spec.total_steps} agent-steps; hyperparameters: "
          f"{hp_text}")
    data = run_training(spec)
    prefix = Path(spec.out) / data["weights"]
    print(f"wrote {prefix}.safetensors and {prefix}.json ({data['agent_steps']} agent-steps, "
          f"{data['cpu_seconds']:.1f} CPU-s of training); curve {Path(spec.out) / 'curve.csv'}")
    if data.get("final"):
        print(f"evaluation on seeds {list(spec.final_seeds)}: {json.dumps(data['final']['summary'])}")
    return data


__all__ = ["CLI_HYPERPARAMS", "CurveCallback", "ON_POLICY", "PROJECT_KEYS", "SB3_ALGORITHMS", "build_model",
           "check_hyperparams", "check_spec", "evaluate_model", "pd_teacher", "pretrain_actor", "sb3_class",
           "spec_from_args", "summarize", "train_from_args", "train_run", "ALGORITHMS"]

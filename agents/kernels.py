"""The controllers' compiled kernels as ``quad_formation_env.warmup`` groups, and what each policy needs.

Groups (``quad_formation_env.warmup.GROUPS`` names them): ``mpc`` (the nominal model's DE-MPC: the
fused cost and generation loop, the nominal rollout of the output compensation), ``rnn`` (the
DE-MPC with an RNN predictor: the scoring of predicted states, the DE's generation kernels, the
RNN's rollout), ``pid`` (the attitude PD torques) and ``rl`` (the RL actors' dense network and observation features).
Each ``*_specs`` function builds example arguments of the exact types the controllers pass
(through the same constructors), so the warm-up compiles, and the cache check looks up, the very
specializations a flight uses.

``prepare(policies, workers)``: the studies' command line compiles the cold groups of a run's
policies before starting its workers (``quad_formation_env.warmup.prepare``).
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from quad_formation_env import dynamics
from quad_formation_env.warmup import prepare as prepare_groups


class _Opaque:
    """A predictor without the compiled fast path (an RNN's, say): the cost scores its predictions."""

    name = "opaque"


def _cost(subsystem: dynamics.Subsystem, fused: bool, n: int = 1, m: int = 1, hp: int = 1):
    from quad_formation_env.config import PublicConfig

    from .mpc import cost as mpc_cost
    from .predictors import NominalPredictor

    w = np.zeros(mpc_cost.N_W)
    w[mpc_cost.W_HP] = w[mpc_cost.W_HU] = hp
    predictor = NominalPredictor(PublicConfig()) if fused else _Opaque()
    z = np.zeros
    return mpc_cost.SubsystemCost(subsystem, predictor, z((n, 6)), z((n, 3)), z((n, 3)), z((n, hp, 6)), z((n, 3)),
                                  z((n, m, hp, 3)), z((n, m)), z((n, m)), w, z((2, 6)), z((2, 3)), z((2, 3)),
                                  np.arange(n), fused)


def _problem():
    """A one-problem DE state of the types ``agents.de.minimize`` builds, its population and trials."""
    from . import de

    n_prob, n_pop = 1, 2
    pop, low = np.zeros((n_prob, n_pop, 3)), np.zeros((n_prob, 3))
    rng_state = np.zeros(n_prob, dtype=np.uint64)
    st = de.new_state(pop, np.zeros((n_prob, n_pop)), low, low.copy(), rng_state, np.zeros((2, n_prob)), de.DEConfig())
    return st, [(de._init_population, (pop, low, low, rng_state))]


def mpc_specs() -> list[tuple]:
    """The ``mpc`` group, the nominal model's DE-MPC: the DE's initial population, the fused cost and
    ``evolve`` loop, the nominal rollout of the compensation (both subsystems share each specialization)."""
    st, specs = _problem()
    n_prob, n_pop, _ = st.pop.shape
    return [*specs, *_cost(dynamics.Subsystem.TRANSLATIONAL, fused=True).kernel_specs(n_prob, n_pop, st),
            *dynamics.rollout_specs()]


def rnn_specs() -> list[tuple]:
    """The ``rnn`` group, the DE-MPC with an RNN predictor: the DE's initial population and generation
    kernels (its Python loop), the scoring of predicted states, the RNN's compiled rollout."""
    from . import de
    from .rnn.core import rollout_specs

    st, specs = _problem()
    n_prob, n_pop, _ = st.pop.shape
    trial = np.zeros_like(st.pop)
    return [*specs, *_cost(dynamics.Subsystem.TRANSLATIONAL, fused=False).kernel_specs(n_prob, n_pop),
            (de.trials_nb, (st, trial)), (de.select_nb, (st, trial, np.zeros((n_prob, n_pop)), 1)),
            *rollout_specs()]


def pid_specs() -> list[tuple]:
    """The ``pid`` group: the attitude PD torques of the cascaded PIDs."""
    from quad_formation_env.attitude import torque_specs

    return torque_specs()


def rl_specs() -> list[tuple]:
    """The ``rl`` group: the RL actors' float64 dense network (``agents.dense``) and their observation
    features (``agents.rl.ObservationFeatures``)."""
    from . import dense, rl

    net = dense.DenseNet.from_layers([(np.zeros((1, 1)), np.zeros(1), "tanh")])
    feats = rl.ObservationFeatures(rl.ObservationLayout(2, 1), 1.0)
    return [(dense._dense_forward_nb, (np.zeros((1, 1)), net.params, net.dims, net.acts, np.zeros((1, 1)))),
            (rl._features_nb, (np.zeros((1, feats.layout.size), np.float32), feats._offsets, np.float32(1.0),
                               np.float32(1.0), np.zeros((1, feats.size), np.float32)))]


def _base_name(name: str) -> str:
    """The preset a tuned-preset file (``PATH.json`` or ``tuned:PATH.json``) is based on; any other spec as it is."""
    from .presets import TUNED_PREFIX

    path = Path(name.removeprefix(TUNED_PREFIX)).expanduser()
    if path.suffix != ".json" or not path.is_file():
        return name
    try:
        return str(json.loads(path.read_text()).get("base", name))
    except (OSError, ValueError, AttributeError):
        return name


def _env_groups(name: str) -> list[str]:
    """The simulator's group of the action mode policy ``name`` declares (both when it declares none)."""
    try:
        from .presets import resolve

        mode = resolve(name).env_overrides().get("action_mode")
    except Exception:  # noqa: BLE001 -- a spec that does not resolve here: its flight will say why
        mode = None
    return {"translational": ["translational"], "thrust_torque": ["env"]}.get(str(mode), ["env", "translational"])


def groups_for(policies: Iterable[str]) -> list[str]:
    """The warm-up groups flights of ``policies`` (preset names ``family[/hierarchy]``, their 0.x names or
    ``sb3:PATH.zip``) compile: the simulator in their action modes and each family's; any other spec:
    every group."""
    out = []
    for name in map(str, policies):
        out += _env_groups(name)
        family = _base_name(name).split("/")[0]
        if family.startswith("rnn_mpc"):
            out.append("rnn")
        elif family.startswith("mpc") or family.startswith("oracle_mpc"):
            out.append("mpc")
        elif family.startswith("pid"):
            out.append("pid")
        elif family == "ppo" or name.startswith("sb3:"):
            out.append("rl")
        else:
            out += ["pid", "mpc", "rnn", "rl"]
    return list(dict.fromkeys(out))


def prepare(policies: Iterable[str], workers: int | None = None) -> bool:
    """Before flying ``policies`` on ``workers`` processes (default: the cores this process may use): say
    so on stderr and compile the cold groups they need, in parallel, so that no worker compiles them
    again; True when it compiled."""
    if workers is None:
        try:
            workers = len(os.sched_getaffinity(0))
        except (AttributeError, OSError):
            workers = os.cpu_count() or 1
    return prepare_groups(groups_for(policies), max(1, workers))

"""The RNN predictor of RNN-DE-MPC (paper sections 4-5): ``HierarchicalMPC(config, predictor="rnn")``.

``RNNPredictor`` implements the ``agents.predictors.Predictor`` protocol with one
``DynamicalRNN`` per subsystem (eqs. 19-21, trained offline by ``quad-formation
train-rnn``). Inside the DE it predicts with the compiled kernel
``agents.rnn.rnn_rollout_np``, batched over all agents' populations at once
(``B = n_agents * NP`` rows, each agent's rows contiguous, each agent with its own
adapted weight copy); tests check it against the torch module to 1e-6.

Online adaptation (eq. 27, Remark 3): after each control step the MPC hands the
measured transition ``x(k-1), u(k-1) -> x(k)`` of every live agent to ``observe``;
``update`` then applies one step of ``agents.rnn.OnlineAdapter`` (W1, W2 of that
agent's copy) before the DE runs, so the step-``k`` optimization predicts with weights
that have seen ``x(k)``. The MPC ships with the law off (``ADAPT_DEFAULT``); ``adapt=True`` switches it on.
``reset`` returns every copy to the offline weights.

RNN-DE-MPC is ``agents.mpc.HierarchicalMPC`` (same cost eqs. 11-16, DE, hierarchy, feedback
compensation eq. 10, warm start, fallback) with this predictor; only the model differs. With a
rotational MPC faster than the RNN's training period (hierarchy "fast") the rotational RNN, a
continuous-time model (eq. 19), is integrated over the rotational period instead
(``RNNPredictor(periods=...)``; midpoint steps no longer than the trained one).
``predictor="rnn"`` loads the shipped weights ``agents/weights/rnn_{translational,
rotational}.{safetensors,json}``; ``load_weights`` checks the metadata (format,
architecture, constants, shapes, SHA-256), and a missing, corrupt or mismatched file
raises ``FileNotFoundError`` / ``ValueError`` naming the file and the fix.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from quad_formation_env.config import PublicConfig

from .predictors import check_batch, check_subsystem
from .rnn import SUBSYSTEMS, AdaptConfig, OnlineAdapter, RNNWeights, rnn_rollout_np
from .weights_io import load_weights

ADAPT_DEFAULT = False
"""Whether RNN-DE-MPC runs the online law (eq. 27) by default: off (``adapt=True`` switches it
on; the measurements behind the default are in the design notes)."""
WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"
"""Where the shipped RNN weights live (``rnn_<subsystem>.safetensors`` + ``.json``)."""


def load_rnn_weights(weights_dir: str | Path | None = None) -> tuple[dict[str, RNNWeights], dict[str, dict]]:
    """``({subsystem: RNNWeights}, {subsystem: json metadata})`` from ``weights_dir`` (default: shipped).

    Raises ``FileNotFoundError`` (with the command that makes the files) or the
    ``ValueError`` of ``agents.weights_io.load_weights`` (corrupt / mismatched file).
    """
    folder = Path(weights_dir) if weights_dir is not None else WEIGHTS_DIR
    weights, metas = {}, {}
    for sub in SUBSYSTEMS:
        stem = folder / f"rnn_{sub}"
        missing = [p.name for p in (stem.with_suffix(".safetensors"), stem.with_suffix(".json")) if not p.exists()]
        if missing:
            raise FileNotFoundError(f"RNN weights {missing} not found in {folder}; make them with "
                                    f"`quad-formation train-rnn --out {folder}`")
        model, meta = load_weights(stem, architecture="dynamical_rnn", subsystem=sub)
        weights[sub], metas[sub] = model.to_weights(), meta
    return weights, metas


class RNNPredictor:
    """The trained dynamical RNNs of both subsystems behind the ``Predictor`` protocol.

    Args:
        weights: ``{"translational": RNNWeights, "rotational": RNNWeights}`` (unbatched,
            offline weights); control period ``dt_s`` must equal ``config.control_dt_s``.
        n_agents: number of quads; each adapts its own copy of W1, W2.
        adapt: apply the online law eq. (27) in ``update`` (False: offline weights only).
        adapt_config: settings of the discretized law (``agents.rnn.AdaptConfig``).
        dt_s: expected control period [s] (checked against the weights).

    ``predict(subsystem, x0 (B, 6), u_seq (B, H, 3), agents (B,) | None) -> (B, H, 6)``
    [m, m/s | rad, rad/s]; with ``agents`` given (rows of each agent contiguous, as the
    MPC passes them) each row uses its agent's adapted weights, with ``None`` the
    offline weights. ``last_error[subsystem]`` holds the latest one-step prediction
    errors ``xh - x`` of the observed agents (``(n, 6)``, physical units).
    """

    name = "rnn"

    def __init__(self, weights: Mapping[str, RNNWeights], n_agents: int, adapt: bool = True,
                 adapt_config: AdaptConfig | None = None, dt_s: float | None = None,
                 periods: Mapping[str, float] | None = None) -> None:
        missing = [s for s in SUBSYSTEMS if s not in weights]
        if missing:
            raise ValueError(f"RNNPredictor needs weights for {list(SUBSYSTEMS)}, missing {missing}")
        base = {}
        for sub in SUBSYSTEMS:
            w = weights[sub]
            if w.subsystem != sub:
                raise ValueError(f"weights given as {sub!r} are for the {w.subsystem!r} subsystem")
            want = dt_s if periods is None else periods.get(sub, dt_s)
            if periods is None and want is not None and abs(w.dt_s - want) > 1e-12:
                raise ValueError(f"{sub} RNN was trained at a control period of {w.dt_s} s, the env runs at "
                                 f"{want} s; retrain with `quad-formation train-rnn` on data at that rate")
            if want is not None and abs(w.dt_s - want) > 1e-12:
                # the RNN is a continuous-time model (eq. 19): integrate it over the MPC's own period
                steps = max(1, round(w.n_substeps * want / w.dt_s))
                w = dataclasses.replace(w, dt_s=float(want), n_substeps=int(steps))
            base[sub] = w
        self.base = base
        self.periods = {s: float(self.base[s].dt_s) for s in SUBSYSTEMS}
        """Period [s] of each subsystem's predictions (``periods`` given: the RNN ODE integrated over it)."""
        self.n_agents, self.adapt = int(n_agents), bool(adapt)
        self.adapters = {s: OnlineAdapter(self.base[s], self.n_agents, adapt_config, enabled=self.adapt)
                         for s in SUBSYSTEMS}
        self.reset()

    @classmethod
    def from_dir(cls, config: PublicConfig, weights_dir: str | Path | None = None, adapt: bool = True,
                 adapt_config: AdaptConfig | None = None, periods: Mapping[str, float] | None = None) -> RNNPredictor:
        """Predictor for ``config.n_quads`` agents from saved weights (default: the shipped ones);
        ``periods``: each subsystem's MPC period (default: the env's control period, checked)."""
        weights, metas = load_rnn_weights(weights_dir)
        pred = cls(weights, config.n_quads, adapt, adapt_config, dt_s=float(config.control_dt_s), periods=periods)
        pred.metadata = metas
        return pred

    # ------------------------------------------------------------ protocol

    def reset(self) -> None:
        """Every agent back to the offline weights; pending observations dropped."""
        for ad in self.adapters.values():
            ad.reset()
        self._pending: dict[str, tuple] = {}
        self._cache: dict[tuple, tuple[RNNWeights, int, int]] = {}
        """(subsystem, agents bytes) -> (stacked weights of the agent groups, n_groups, rows per group)."""
        self.last_error = {s: np.zeros((0, 6)) for s in SUBSYSTEMS}

    def predict(self, subsystem: str, x0: np.ndarray, u_seq: np.ndarray,
                agents: np.ndarray | None = None) -> np.ndarray:
        """``(B, H, 6)`` RNN states at the end of each period (see the class docstring)."""
        subsystem = check_subsystem(subsystem)
        x0, u_seq = check_batch(x0, u_seq)
        if agents is None or not self.adapt:
            return rnn_rollout_np(self.base[subsystem], x0, u_seq)
        agents = np.asarray(agents, dtype=np.int64)
        h = u_seq.shape[1]
        key = (subsystem, agents.tobytes())
        hit = self._cache.get(key)  # the DE asks 50 times per step with the same rows: skip the checks
        if hit is None:
            if agents.shape != (len(x0),):
                raise ValueError(f"agents must have shape ({len(x0)},), got {agents.shape}")
            if len(x0) == 0:
                return np.zeros((0, h, 6))
            if agents.min() < 0 or agents.max() >= self.n_agents:
                raise ValueError(f"agent indices must be in [0, {self.n_agents}), got {agents.min()}..{agents.max()}")
            starts = np.flatnonzero(np.r_[True, agents[1:] != agents[:-1]])
            per = len(agents) // len(starts)
            if not (per * len(starts) == len(agents) and np.all(np.diff(np.r_[starts, len(agents)]) == per)):
                out = np.empty((len(x0), h, 6))  # irregular rows: one call per agent
                for a in np.unique(agents):
                    rows = agents == a
                    out[rows] = rnn_rollout_np(self._single(subsystem, int(a)), x0[rows], u_seq[rows])
                return out
            groups = agents[starts]
            cur = self.adapters[subsystem].weights
            hit = (cur.with_w(cur.w1[groups], cur.w2[groups], trusted=True), len(groups), per)
            self._cache[key] = hit
        w, n_groups, per = hit
        out = rnn_rollout_np(w, x0.reshape(n_groups, per, 6), u_seq.reshape(n_groups, per, h, 3))
        return out.reshape(len(x0), h, 6)

    def observe(self, subsystem: str, x_prev: np.ndarray, u_prev: np.ndarray, x_now: np.ndarray,
                agents: np.ndarray) -> None:
        """Store the measured transition ``x_prev (n, 6) --u_prev (n, 3)--> x_now (n, 6)`` of ``agents (n,)``."""
        check_subsystem(subsystem)
        agents = np.asarray(agents, dtype=np.int64).reshape(-1)
        arrays = [np.asarray(a, dtype=np.float64) for a in (x_prev, u_prev, x_now)]
        n = len(agents)
        if arrays[0].shape != (n, 6) or arrays[1].shape != (n, 3) or arrays[2].shape != (n, 6):
            raise ValueError(f"observe needs x_prev ({n}, 6), u_prev ({n}, 3), x_now ({n}, 6), got "
                             f"{[a.shape for a in arrays]}")
        self._pending[subsystem] = (agents, *arrays)

    def update(self) -> None:
        """One step of the online law (eq. 27) per observed agent and subsystem; others unchanged."""
        for sub, (agents, x_prev, u_prev, x_now) in self._pending.items():
            if len(agents) == 0:
                continue
            ad = self.adapters[sub]
            old = ad.weights
            full = [np.repeat(a[:1], self.n_agents, axis=0) for a in (x_prev, u_prev, x_now)]
            for f, a in zip(full, (x_prev, u_prev, x_now), strict=True):
                f[agents] = a
            err = ad.update(*full)
            self.last_error[sub] = err[agents]
            if self.adapt and len(np.unique(agents)) < self.n_agents:
                keep = np.ones(self.n_agents, dtype=bool)
                keep[agents] = False
                w1, w2 = ad.weights.w1.copy(), ad.weights.w2.copy()
                w1[keep], w2[keep] = old.w1[keep], old.w2[keep]
                ad.weights = ad.weights.with_w(w1, w2, trusted=True)
        self._pending = {}
        self._cache = {}

    # ------------------------------------------------------------ helpers

    def _single(self, subsystem: str, agent: int) -> RNNWeights:
        cur = self.adapters[subsystem].weights
        return cur.with_w(cur.w1[agent], cur.w2[agent], trusted=True)

    def weights_of(self, subsystem: str, agent: int) -> RNNWeights:
        """Current (adapted) unbatched weights of one agent, e.g. for ``DynamicalRNN.from_weights``."""
        check_subsystem(subsystem)
        return self._single(subsystem, int(agent))


__all__ = ["ADAPT_DEFAULT", "RNNPredictor", "load_rnn_weights", "WEIGHTS_DIR"]

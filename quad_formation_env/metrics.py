"""Episode records and the evaluation metrics (paper eq. 48; see Evaluate and compare, docs/evaluate.md).

``EpisodeRecord`` holds the arrays of one episode; ``EpisodeRecorder`` fills one
from a ``QuadFormationParallelEnv``; ``compute_metrics`` turns it into figures.

Metrics (all from the recorded true states, never from float32 observations):

==================  ==============================================================================
iae                 eq. (48): ``1/(N H_T) sum_i sum_{k=1}^{H_T} ||p_i(k) - r_i(k)||^2 + ||eta_i(k) - eta_r,i(k)||^2``
                    on the grid ``t_k = k / grid_hz`` (4 Hz, the paper's f_s) whatever the record's
                    rate; r_i are the per-agent references (Remark 1), eta = (phi, theta, psi)
                    against the eq. (1) attitude reference, no angle wrapping; H_T = the number of
                    grid points inside the record. Records at other rates are linearly interpolated
                    onto the grid (exact when the grid points are samples). Crashed quads stay in
                    the sum with their frozen state. ``iae_position`` / ``iae_attitude`` are the two parts.
formation_rmse_m    ``sqrt(mean ||p_i - (p_leader + offset_i)||^2)`` over followers and grid steps k >= 1
                    (NaN with a single quad).
path_rmse_m         ``sqrt(mean ||p_i - (p_traj + offset_i)||^2)`` over all quads and grid steps k >= 1.
min_pair_distance_m smallest distance between two live quads at k = 0 and on the grid (inf for one quad).
collisions          pair-steps (unordered pairs, grid steps k = 1..H_T) of live quads closer than D_safe (eq. 8).
comm_losses         pair-steps of live graph neighbours farther than D_com (eq. 9), on the grid.
violations          component-steps (grid steps k = 1..H_T) outside the Table 2 state constraints:
                    ``|phi|, |theta| > roll_pitch_rad``, ``|psi| > yaw_rad``, any Euler rate > ``rate_radps``.
rate_samples        live Euler-rate samples on the grid (3 per live quad and grid step): the denominator
                    of a violation share (3000 for the paper: 5 quads x 200 steps x 3 rates).
crashes             number of quads that crashed.
ms_per_step         median controller compute time per control step [ms] (NaN when not recorded).
ms_per_period       controller compute time per grid period [ms] (all control steps inside it: a
                    multi-rate controller's every solve), the mean over the episode.

Every metric is taken on the grid (4 Hz for the paper), so controllers running at 4 Hz, 20 Hz or
any other rate are scored and counted alike.
==================  ==============================================================================

"Live" uses ``done_steps`` when given (quad i counts up to and including sample
``done_steps[i]``); otherwise every quad counts at every sample.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .params import Limits
from .rewards import violation_count
from .state import ATTITUDE, POSITION

_ARRAYS = ("times_s", "states", "actions", "ref_positions", "path_positions", "attitude_refs", "rewards", "crashed",
           "adjacency", "compute_time_s", "done_steps")


@dataclass
class EpisodeRecord:
    """Arrays of one episode of T control steps and N quads (float64 unless noted).

    Attributes:
        times_s: (T+1,) sample times [s] (index 0 = after reset).
        states: (T+1, N, 12) true states [m, m/s, rad, rad/s].
        actions: (T, N, 4) applied inputs ``[U1, U2, U3, U4]`` (``U1`` in N, the torques in N m).
        ref_positions: (T+1, N, 3) per-agent position references r_i (Remark 1) [m].
        path_positions: (T+1, N, 3) desired path p_traj(t) + offset_i [m].
        attitude_refs: (T+1, N, 3) attitude references (phi_r, theta_r, psi_r) [rad].
        rewards: (T, N) per-agent rewards.
        crashed: (N,) bool.
        d_safe_m: anti-collision distance D_safe [m].
        d_com_m: communication distance D_com [m].
        adjacency: (N, N) bool communication graph.
        limits: Table 2 limits.
        control_hz: control rate of the record [Hz].
        leader: leader index.
        offsets_m: (N, 3) formation offsets [m] (for ``formation_rmse_m``).
        compute_time_s: (T,) controller compute time per step [s], optional.
        done_steps: (N,) int, last sample index at which quad i was live, optional.
    """

    times_s: np.ndarray
    states: np.ndarray
    actions: np.ndarray
    ref_positions: np.ndarray
    path_positions: np.ndarray
    attitude_refs: np.ndarray
    rewards: np.ndarray
    crashed: np.ndarray
    d_safe_m: float
    d_com_m: float
    adjacency: np.ndarray
    limits: Limits
    control_hz: float
    leader: int = 0
    offsets_m: np.ndarray | None = None
    compute_time_s: np.ndarray | None = None
    done_steps: np.ndarray | None = None

    def __post_init__(self) -> None:
        t1, n = np.shape(self.states)[:2]
        expect = {
            "times_s": (t1,), "states": (t1, n, 12), "actions": (t1 - 1, n, 4), "ref_positions": (t1, n, 3),
            "path_positions": (t1, n, 3), "attitude_refs": (t1, n, 3), "rewards": (t1 - 1, n), "crashed": (n,),
            "adjacency": (n, n),
        }
        for name, shape in expect.items():
            if np.shape(getattr(self, name)) != shape:
                raise ValueError(f"EpisodeRecord.{name} must have shape {shape}, got {np.shape(getattr(self, name))}")
        if self.compute_time_s is not None and np.shape(self.compute_time_s) != (t1 - 1,):
            raise ValueError(f"EpisodeRecord.compute_time_s must have shape {(t1 - 1,)}")
        if self.done_steps is not None and np.shape(self.done_steps) != (n,):
            raise ValueError(f"EpisodeRecord.done_steps must have shape {(n,)}")
        if self.offsets_m is not None and np.shape(self.offsets_m) != (n, 3):
            raise ValueError(f"EpisodeRecord.offsets_m must have shape {(n, 3)}")

    @property
    def n_quads(self) -> int:
        return int(np.shape(self.states)[1])

    def save_npz(self, path: str | Path) -> None:
        """Write all fields to a compressed ``.npz`` (limits and scalars as JSON; no pickle)."""
        arrays = {k: np.asarray(getattr(self, k)) for k in _ARRAYS if getattr(self, k) is not None}
        if self.offsets_m is not None:
            arrays["offsets_m"] = np.asarray(self.offsets_m)
        meta = {"d_safe_m": self.d_safe_m, "d_com_m": self.d_com_m, "control_hz": self.control_hz,
                "leader": int(self.leader), "limits": dataclasses.asdict(self.limits)}
        np.savez_compressed(path, meta=np.array(json.dumps(meta)), **arrays)

    @classmethod
    def load_npz(cls, path: str | Path) -> EpisodeRecord:
        """Read a record written by ``save_npz``."""
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            fields = {k: data[k] for k in (*_ARRAYS, "offsets_m") if k in data.files}
        lim = {k: tuple(v) if isinstance(v, list) else v for k, v in meta.pop("limits").items()}
        return cls(limits=Limits(**lim), **meta, **fields)


class EpisodeRecorder:
    """Builds an ``EpisodeRecord`` while a ``QuadFormationParallelEnv`` runs.

    Usage: ``rec = EpisodeRecorder(env); env.reset(seed=0); rec.start()``; after every
    ``env.step``: ``rec.add(rewards, terminations, infos, compute_time_s=None)``;
    finally ``record = rec.finish()``. Reads the true states and the references of every
    quad (done ones included) from the env.
    """

    def __init__(self, env) -> None:
        self.env = env.unwrapped
        self._agents = list(self.env.possible_agents)

    def start(self) -> None:
        """Record the state right after ``env.reset``."""
        n = len(self._agents)
        self._rows: dict[str, list] = {k: [] for k in ("times", "states", "ref", "path", "att")}
        self._actions, self._rewards, self._compute = [], [], []
        self._crashed = np.zeros(n, bool)
        self._done = np.full(n, -1)
        self._sample()

    def _sample(self) -> None:
        refs = self.env.references
        self._rows["times"].append(self.env.time_s)
        self._rows["states"].append(self.env.physical_state)
        self._rows["ref"].append(refs["ref_position"])
        self._rows["path"].append(refs["path_position"])
        self._rows["att"].append(refs["attitude_ref"])

    def add(self, rewards: dict, terminations: dict, infos: dict, compute_time_s: float | None = None) -> None:
        """Record one ``env.step`` (its rewards, terminations and infos dicts)."""
        n, k = len(self._agents), len(self._rows["times"])
        act, rew = np.zeros((n, 4)), np.zeros(n)
        for i, a in enumerate(self._agents):
            if a in infos:
                act[i], rew[i] = infos[a]["applied_action"], rewards[a]
                if terminations[a]:
                    self._crashed[i] = True
            elif self._done[i] < 0:
                self._done[i] = k - 1
        self._actions.append(act)
        self._rewards.append(rew)
        self._compute.append(np.nan if compute_time_s is None else float(compute_time_s))
        self._sample()

    def finish(self) -> EpisodeRecord:
        """The ``EpisodeRecord`` of the samples so far."""
        cfg, n, r = self.env.config, len(self._agents), self._rows
        compute = np.array(self._compute)
        done = np.where(self._done >= 0, self._done, len(r["times"]) - 1)
        return EpisodeRecord(
            times_s=np.array(r["times"]), states=np.stack(r["states"]),
            actions=np.array(self._actions).reshape(-1, n, 4), ref_positions=np.stack(r["ref"]),
            path_positions=np.stack(r["path"]), attitude_refs=np.stack(r["att"]),
            rewards=np.array(self._rewards).reshape(-1, n), crashed=self._crashed.copy(),
            d_safe_m=cfg.d_safe_m, d_com_m=cfg.d_com_m, adjacency=np.array(cfg.formation.adjacency),
            limits=cfg.limits, control_hz=cfg.control_hz, leader=cfg.formation.leader,
            offsets_m=np.array(cfg.formation.offsets_m),
            compute_time_s=None if compute.size == 0 or np.all(np.isnan(compute)) else compute, done_steps=done,
        )


# ---------------------------------------------------------------- metrics


def _on_grid(record: EpisodeRecord, grid_hz: float) -> tuple[np.ndarray, callable]:
    """Grid times k / grid_hz, k = 1..H_T within the record, and an interpolator of (T+1, ...) arrays."""
    t = np.asarray(record.times_s, dtype=float)
    h_t = int(np.floor((t[-1] - t[0]) * grid_hz + 1e-9))
    grid = t[0] + np.arange(1, h_t + 1) / grid_hz

    def sample(x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        flat = x.reshape(len(t), -1)
        idx = np.searchsorted(t, grid - 1e-9)
        exact = np.abs(t[np.minimum(idx, len(t) - 1)] - grid) <= 1e-9
        if np.all(exact):
            return x[idx]
        cols = [np.interp(grid, t, flat[:, c]) for c in range(flat.shape[1])]
        return np.stack(cols, -1).reshape((len(grid),) + x.shape[1:])

    return grid, sample


def _live_on_grid(record: EpisodeRecord, live: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """(H_T, N) bool: quad live at each grid point (at the first sample at or after it)."""
    t = np.asarray(record.times_s, dtype=float)
    idx = np.minimum(np.searchsorted(t, grid - 1e-9), len(t) - 1)
    return live[idx]


def _live(record: EpisodeRecord) -> np.ndarray:
    """(T+1, N) bool: quad live at each sample."""
    t1, n = record.states.shape[:2]
    if record.done_steps is None:
        return np.ones((t1, n), bool)
    return np.arange(t1)[:, None] <= np.asarray(record.done_steps)[None, :]


def compute_metrics(record: EpisodeRecord, grid_hz: float = 4.0) -> dict[str, float]:
    """The figures of one episode (see the module docstring for each definition)."""
    if not grid_hz > 0:
        raise ValueError(f"grid_hz must be > 0, got {grid_hz}")
    states = np.asarray(record.states, dtype=float)
    n = states.shape[1]
    grid, sample = _on_grid(record, grid_hz)
    out: dict[str, float] = {}
    with np.errstate(invalid="ignore", over="ignore"):
        if len(grid):
            s, ref, path, att = (sample(x) for x in (states, record.ref_positions, record.path_positions,
                                                     record.attitude_refs))
            pos = s[..., POSITION]
            e_pos = np.sum((pos - ref) ** 2, -1)
            e_att = np.sum((s[..., ATTITUDE] - att) ** 2, -1)
            out["iae"] = _finite_or_inf(np.mean(e_pos + e_att))
            out["iae_position"] = _finite_or_inf(np.mean(e_pos))
            out["iae_attitude"] = _finite_or_inf(np.mean(e_att))
            out["path_rmse_m"] = _finite_or_inf(np.sqrt(np.mean(np.sum((pos - path) ** 2, -1))))
            if n > 1 and record.offsets_m is not None:
                followers = np.arange(n) != record.leader
                target = pos[:, record.leader : record.leader + 1] + np.asarray(record.offsets_m)
                err = np.sum((pos - target) ** 2, -1)[:, followers]
                out["formation_rmse_m"] = _finite_or_inf(np.sqrt(np.mean(err)))
            else:
                out["formation_rmse_m"] = float("nan")
        else:
            out.update(iae=float("nan"), iae_position=float("nan"), iae_attitude=float("nan"),
                       path_rmse_m=float("nan"), formation_rmse_m=float("nan"))
        # every count below is taken on the same grid k = 1..H_T (states interpolated where the grid
        # points are not samples), so a controller running at another rate is counted alike
        live = _live(record)
        if len(grid):
            s_all, live_g = sample(states), _live_on_grid(record, live, grid)
        else:
            s_all, live_g = states[:0], live[:0]
        pos_all = s_all[..., POSITION]
        iu, ju = np.triu_indices(n, 1)
        d = np.linalg.norm(pos_all[:, ju] - pos_all[:, iu], axis=-1)  # (H_T, pairs)
        pair_live = live_g[:, iu] & live_g[:, ju]
        d_live = np.where(pair_live & np.isfinite(d), d, np.inf)
        d0 = np.linalg.norm(states[0, ju, :][:, POSITION] - states[0, iu, :][:, POSITION], axis=-1)
        d_min = min(float(d_live.min()) if d_live.size else float("inf"),
                    float(d0[np.isfinite(d0)].min()) if np.isfinite(d0).any() else float("inf"))
        out["min_pair_distance_m"] = d_min
        out["collisions"] = int(np.sum(d_live < record.d_safe_m))
        graph = np.asarray(record.adjacency, bool)[iu, ju]
        out["comm_losses"] = int(np.sum(pair_live & graph & (d > record.d_com_m)))
        lim = record.limits
        viol = violation_count(s_all, lim)
        out["violations"] = int(np.sum(viol * live_g))
        out["rate_samples"] = int(3 * np.sum(live_g))
    out["crashes"] = int(np.sum(record.crashed))
    ct = record.compute_time_s
    known = ct is not None and np.any(np.isfinite(ct))
    out["ms_per_step"] = float(np.nanmedian(ct) * 1e3) if known else float("nan")
    out["ms_per_period"] = float(np.nansum(ct) * 1e3 / len(grid)) if known and len(grid) else float("nan")
    return out


def _finite_or_inf(x: float) -> float:
    x = float(x)
    return x if np.isfinite(x) else float("inf")

"""Per-agent observation layout and the batched builder.

Each agent observes one flat float32 vector; ``ObservationLayout`` names its
slices (``layout.slices["position_error"]``) so no consumer indexes by number.
Relative quantities are ``other - own``. Neighbours are all other quads in index
order (skipping the agent itself); those farther than ``D_com`` are masked to zero
and flagged 0 in ``neighbor_mask``.

========================  ===========  ===============================================
name                      size         meaning [units]
========================  ===========  ===============================================
state                     12           own state, ``state.STATE_NAMES`` order
ref_position              3            own reference position r_i(k) [m]
ref_velocity              3            reference velocity [m/s]
ref_acceleration          3            reference acceleration [m/s^2]
position_error            3            r_i(k) - p_i(k) [m]
preview                   3 H          r_i(k+j) - p_i(k), j = 1..H [m]
attitude_ref              3            (phi_r, theta_r, psi_r) from eq. (1) [rad]
neighbor_rel_position     3 (N-1)      p_r - p_i of each other quad [m]
neighbor_rel_velocity     3 (N-1)      v_r - v_i [m/s]
neighbor_mask             N-1          1 if d_ir <= D_com (in range), else 0
leader_flag               1            1 for the leader
offset                    3            formation offset from the leader [m]
time_left                 1            fraction of the scenario still to fly
========================  ===========  ===============================================

Every entry is clipped to ``[-OBS_BOUND, OBS_BOUND]`` and non-finite values are
replaced, so observations stay inside the declared space even after a blow-up.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from .jit import inner
from .state import POSITION, STATE_DIM, VELOCITY, XDOT, YDOT, ZDOT, X, Y, Z

OBS_BOUND = 1.0e6


@dataclass(frozen=True)
class ObservationLayout:
    """Named slices of the per-agent observation for ``n_quads`` and ``preview_steps``."""

    n_quads: int
    preview_steps: int

    @functools.cached_property
    def sizes(self) -> dict[str, int]:
        """Part name -> size, in order (computed once; do not modify)."""
        m = self.n_quads - 1
        return {
            "state": STATE_DIM,
            "ref_position": 3,
            "ref_velocity": 3,
            "ref_acceleration": 3,
            "position_error": 3,
            "preview": 3 * self.preview_steps,
            "attitude_ref": 3,
            "neighbor_rel_position": 3 * m,
            "neighbor_rel_velocity": 3 * m,
            "neighbor_mask": m,
            "leader_flag": 1,
            "offset": 3,
            "time_left": 1,
        }

    @functools.cached_property
    def slices(self) -> dict[str, slice]:
        """Part name -> slice of the observation (computed once; do not modify)."""
        out, start = {}, 0
        for name, size in self.sizes.items():
            out[name] = slice(start, start + size)
            start += size
        return out

    @property
    def size(self) -> int:
        return sum(self.sizes.values())

    def get(self, obs: np.ndarray, name: str) -> np.ndarray:
        """The named part of ``obs (..., size)``; multi-row parts come back shaped
        ``(..., rows, 3)`` (preview: ``(..., H, 3)``, neighbours: ``(..., N-1, 3)``)."""
        part = obs[..., self.slices[name]]
        if name in ("preview", "neighbor_rel_position", "neighbor_rel_velocity"):
            return part.reshape(part.shape[:-1] + (-1, 3))
        return part


def neighbor_indices(n_quads: int) -> np.ndarray:
    """(N, N-1) index of the other quads, in order, for each agent."""
    idx = np.arange(n_quads)
    return np.stack([np.delete(idx, i) for i in idx]) if n_quads > 1 else np.zeros((1, 0), dtype=int)


def build_observations(
    layout: ObservationLayout,
    states: np.ndarray,
    ref_pos: np.ndarray,
    ref_vel: np.ndarray,
    ref_acc: np.ndarray,
    preview_pos: np.ndarray,
    attitude_ref: np.ndarray,
    offsets: np.ndarray,
    leader: int,
    d_com_m: float,
    time_left: np.ndarray | float,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """Observations ``(..., N, size)`` float32.

    Args:
        states: (..., N, 12); ref_pos, ref_vel, ref_acc: (..., N, 3); preview_pos:
        (..., N, H, 3) absolute reference positions for j = 1..H; attitude_ref:
        (..., N, 3); offsets: (N, 3); time_left: (...,) or scalar in [0, 1].
    """
    sl = layout.slices
    batch = states.shape[:-2]
    n = layout.n_quads
    if out is None:
        out = np.empty(batch + (n, layout.size), dtype=np.float32)
    pos = states[..., POSITION]
    vel = states[..., VELOCITY]
    out[..., sl["state"]] = states
    out[..., sl["ref_position"]] = ref_pos
    out[..., sl["ref_velocity"]] = ref_vel
    out[..., sl["ref_acceleration"]] = ref_acc
    out[..., sl["position_error"]] = ref_pos - pos
    out[..., sl["preview"]] = (preview_pos - pos[..., None, :]).reshape(batch + (n, -1))
    out[..., sl["attitude_ref"]] = attitude_ref
    if n > 1:
        nb = neighbor_indices(n)
        rel_p = pos[..., nb, :] - pos[..., :, None, :]
        rel_v = vel[..., nb, :] - vel[..., :, None, :]
        in_range = np.linalg.norm(rel_p, axis=-1) <= d_com_m
        out[..., sl["neighbor_rel_position"]] = (rel_p * in_range[..., None]).reshape(batch + (n, -1))
        out[..., sl["neighbor_rel_velocity"]] = (rel_v * in_range[..., None]).reshape(batch + (n, -1))
        out[..., sl["neighbor_mask"]] = in_range
    out[..., sl["leader_flag"]] = 0.0
    out[..., leader, sl["leader_flag"]] = 1.0
    out[..., sl["offset"]] = offsets
    out[..., sl["time_left"]] = np.asarray(time_left, dtype=np.float32).reshape(batch + (1, 1))
    np.nan_to_num(out, copy=False, nan=0.0, posinf=OBS_BOUND, neginf=-OBS_BOUND)
    np.clip(out, -OBS_BOUND, OBS_BOUND, out=out)
    return out


# ---------------------------------------------------------------- compiled twin (SwarmCore)

OBS_ORDER = (
    "state", "ref_position", "ref_velocity", "ref_acceleration", "position_error", "preview", "attitude_ref",
    "neighbor_rel_position", "neighbor_rel_velocity", "neighbor_mask", "leader_flag", "offset", "time_left",
)
"""Observation parts in layout order (the compiled writer checks it against ``ObservationLayout``)."""


@inner
def _f32(x, bound):
    """float32 cast + ``nan_to_num`` + clip to [-bound, bound], as ``build_observations`` does."""
    y = np.float32(x)
    if y != y:
        return np.float32(0.0)
    if y > bound:
        return np.float32(bound)
    if y < -bound:
        return np.float32(-bound)
    return y


@inner
def write_obs_nb(states, i, ref_pos, ref_vel, ref_acc, preview, att_ref, offsets, leader, d_com, time_left,
                  st, bound, o):
    """Observation of quad i of one swarm into o (D,) float32; layout offsets st (13,)."""
    n = states.shape[0]
    s = states[i]
    for j in range(STATE_DIM):
        o[st[0] + j] = _f32(s[j], bound)
    pos = (s[X], s[Y], s[Z])
    vel = (s[XDOT], s[YDOT], s[ZDOT])
    for c in range(3):
        o[st[1] + c] = _f32(ref_pos[c], bound)
        o[st[2] + c] = _f32(ref_vel[c], bound)
        o[st[3] + c] = _f32(ref_acc[c], bound)
        o[st[4] + c] = _f32(ref_pos[c] - pos[c], bound)
        o[st[6] + c] = _f32(att_ref[c], bound)
        o[st[11] + c] = _f32(offsets[i, c], bound)
    for j in range(preview.shape[0]):
        for c in range(3):
            o[st[5] + 3 * j + c] = _f32(preview[j, c] - pos[c], bound)
    q = 0
    for r in range(n):
        if r == i:
            continue
        dx, dy, dz = states[r, X] - pos[0], states[r, Y] - pos[1], states[r, Z] - pos[2]
        scale = 1.0 if np.sqrt(dx * dx + dy * dy + dz * dz) <= d_com else 0.0
        o[st[7] + 3 * q] = _f32(dx * scale, bound)
        o[st[7] + 3 * q + 1] = _f32(dy * scale, bound)
        o[st[7] + 3 * q + 2] = _f32(dz * scale, bound)
        o[st[8] + 3 * q] = _f32((states[r, XDOT] - vel[0]) * scale, bound)
        o[st[8] + 3 * q + 1] = _f32((states[r, YDOT] - vel[1]) * scale, bound)
        o[st[8] + 3 * q + 2] = _f32((states[r, ZDOT] - vel[2]) * scale, bound)
        o[st[9] + q] = np.float32(scale)
        q += 1
    o[st[10]] = np.float32(1.0 if i == leader else 0.0)
    o[st[12]] = _f32(time_left, bound)

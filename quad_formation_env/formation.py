"""Formation shapes, leader and offsets, communication topology, per-agent references.

Remark 1: the leader tracks the trajectory; follower i tracks
``p_leader(k) + offset_i``, and its horizon preview is
``p_leader(k) + offset_i + (p_traj(k+j) - p_traj(k))`` (the leader's actual position
as trace point plus the known trajectory's feed-forward). The attitude reference is
``psi_r`` and the ``phi_r, theta_r`` that eq. (1) needs for the reference
acceleration, independent of the controller.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .dynamics import tilt_from_translational
from .params import GRAVITY_MPS2


@dataclass(frozen=True)
class Formation:
    """A leader-follower formation of N quads.

    Attributes:
        offsets_m: (N, 3) desired position of each quad relative to the leader [m]
            (the leader's row is zero).
        initial_positions_m: (N, 3) start positions [m].
        leader: index of the leader.
        adjacency: (N, N) symmetric boolean communication graph, no self loops, connected.
        name: preset name.
    """

    offsets_m: np.ndarray
    initial_positions_m: np.ndarray
    leader: int = 0
    adjacency: np.ndarray | None = None
    name: str = "custom"

    def __post_init__(self) -> None:
        off = np.array(self.offsets_m, dtype=float)
        init = np.array(self.initial_positions_m, dtype=float)
        n = len(off)
        if off.shape != (n, 3) or init.shape != (n, 3) or n < 1:
            raise ValueError(f"offsets_m and initial_positions_m must both be (N, 3), got {off.shape}, {init.shape}")
        if not (np.all(np.isfinite(off)) and np.all(np.isfinite(init))):
            raise ValueError("formation offsets and initial positions must be finite")
        if not 0 <= self.leader < n:
            raise ValueError(f"leader index {self.leader} out of range for {n} quads")
        if np.any(off[self.leader] != 0):
            raise ValueError(f"the leader's offset must be zero, got {off[self.leader]}")
        adj = star_topology(n, self.leader) if self.adjacency is None else np.array(self.adjacency, dtype=bool)
        check_topology(adj)
        for name, value in (("offsets_m", off), ("initial_positions_m", init), ("adjacency", adj)):
            value.setflags(write=False)
            object.__setattr__(self, name, value)

    @property
    def n_quads(self) -> int:
        return len(self.offsets_m)

    def __eq__(self, other: object) -> bool:
        arrays = ("offsets_m", "initial_positions_m", "adjacency")
        return (
            isinstance(other, Formation)
            and all(np.array_equal(getattr(self, k), getattr(other, k)) for k in arrays)
            and (self.leader, self.name) == (other.leader, other.name)
        )

    __hash__ = None  # type: ignore[assignment]


def star_topology(n: int, center: int) -> np.ndarray:
    """(n, n) adjacency of a star around ``center``."""
    adj = np.zeros((n, n), dtype=bool)
    adj[center, :] = adj[:, center] = True
    adj[center, center] = False
    return adj


def make_topology(kind: str, n: int, leader: int) -> np.ndarray:
    """Adjacency by name: "star" (around the leader), "ring", "chain", "complete"."""
    if kind == "star":
        return star_topology(n, leader)
    adj = np.zeros((n, n), dtype=bool)
    if kind == "complete":
        adj[:] = True
    elif kind in ("ring", "chain"):
        i = np.arange(n - 1)
        adj[i, i + 1] = adj[i + 1, i] = True
        if kind == "ring" and n > 2:
            adj[0, n - 1] = adj[n - 1, 0] = True
    else:
        raise ValueError(f"unknown topology {kind!r}; valid: ['chain', 'complete', 'ring', 'star']")
    np.fill_diagonal(adj, False)
    return adj


def check_topology(adj: np.ndarray) -> None:
    """Raise ValueError unless ``adj`` is square, symmetric, loop-free and connected."""
    n = len(adj)
    if adj.shape != (n, n) or not np.array_equal(adj, adj.T) or np.any(np.diag(adj)):
        raise ValueError("adjacency must be a symmetric (N, N) boolean matrix with no self loops")
    lost = np.flatnonzero(~_reached(adj, 0)).tolist()
    if lost:
        raise ValueError(f"topology is disconnected: quads {lost} are unreachable from quad 0")


def _reached(adj: np.ndarray, root: int) -> np.ndarray:
    """(N,) bool: nodes reachable from ``root`` over the links of ``adj`` (breadth first)."""
    seen = np.zeros(len(adj), dtype=bool)
    seen[root] = True
    frontier = seen.copy()
    while frontier.any():
        frontier = adj[frontier].any(axis=0) & ~seen
        seen |= frontier
    return seen


def unreachable_at_start(formation: Formation, d_com_m: float) -> list[int]:
    """Quads the leader cannot reach at the start over graph links no longer than ``d_com_m``
    (between the nominal initial positions); empty when communication is connected."""
    p = formation.initial_positions_m
    dist = np.linalg.norm(p[:, None, :] - p[None, :, :], axis=-1)
    return np.flatnonzero(~_reached(formation.adjacency & (dist <= d_com_m), formation.leader)).tolist()


def paper_square(start_m=(5.0, 0.0, 0.0), topology: str = "star") -> Formation:
    """Section 7.2: 5 quads in a square, leader = the 3rd quad (index 2).

    With the default ``start_m`` (the helix's start) the initial positions are the
    paper's [0,5,0], [10,5,0], [5,0,0], [0,-5,0], [10,-5,0] m.
    """
    off = np.array([[-5, 5, 0], [5, 5, 0], [0, 0, 0], [-5, -5, 0], [5, -5, 0]], dtype=float)
    return _around(off, 2, start_m, "paper_square", topology)


def _around(offsets: np.ndarray, leader: int, start_m, name: str, topology: str) -> Formation:
    start = np.asarray(start_m, dtype=float)
    n = len(offsets)
    return Formation(offsets, start + offsets, leader, make_topology(topology, n, leader), name)


def line(n: int, spacing_m: float = 4.0, start_m=(0.0, 0.0, 0.0), topology: str = "star") -> Formation:
    """Quads abreast along y, leader in the middle."""
    _check_n(n, spacing_m)
    leader = n // 2
    off = np.zeros((n, 3))
    off[:, 1] = (leader - np.arange(n)) * spacing_m
    return _around(off, leader, start_m, f"line{n}", topology)


def v_shape(n: int, spacing_m: float = 4.0, start_m=(0.0, 0.0, 0.0), topology: str = "star") -> Formation:
    """A V (chevron) with the leader at the apex (index 0), wings trailing along -x."""
    _check_n(n, spacing_m)
    k = np.arange(1, n)
    rank = (k + 1) // 2
    side = np.where(k % 2 == 1, 1.0, -1.0)
    off = np.zeros((n, 3))
    off[1:, 0] = -rank * spacing_m
    off[1:, 1] = side * rank * spacing_m
    return _around(off, 0, start_m, f"v{n}", topology)


def grid(n: int, spacing_m: float = 4.0, start_m=(0.0, 0.0, 0.0), topology: str = "star") -> Formation:
    """Rows of ceil(sqrt(n)) quads in the x-y plane, leader nearest the centre."""
    _check_n(n, spacing_m)
    cols = int(np.ceil(np.sqrt(n)))
    idx = np.arange(n)
    pts = np.stack([(idx % cols) * spacing_m, (idx // cols) * spacing_m, np.zeros(n)], -1)
    leader = int(np.argmin(np.linalg.norm(pts - pts.mean(0), axis=1)))
    return _around(pts - pts[leader], leader, start_m, f"grid{n}", topology)


def _check_n(n: int, spacing_m: float) -> None:
    if int(n) != n or n < 1:
        raise ValueError(f"a formation needs n >= 1 quads, got {n}")
    if not spacing_m > 0:
        raise ValueError(f"spacing_m must be > 0, got {spacing_m}")


def _paper_square_n(n: int = 5, **kwargs) -> Formation:
    if n != 5:
        raise ValueError(f"the paper_square formation has 5 quads, got n_quads={n}")
    return paper_square(**kwargs)


FORMATIONS = {"paper_square": _paper_square_n, "line": line, "v": v_shape, "grid": grid}


def position_references(
    formation: Formation, leader_position_m: np.ndarray, traj_now_m: np.ndarray, traj_future_m: np.ndarray
) -> np.ndarray:
    """Per-agent position references over a horizon (Remark 1).

    Args:
        leader_position_m: (..., 3) the leader's measured position at step k.
        traj_now_m: (..., 3) trajectory position p_traj(k).
        traj_future_m: (..., H, 3) p_traj(k+j), j = 0..H-1 (j = 0 gives the current reference).
    Returns:
        (..., N, H, 3): the leader's row is the trajectory itself; follower i's is
        ``p_leader(k) + offset_i + (p_traj(k+j) - p_traj(k))``.
    """
    shift = traj_future_m - traj_now_m[..., None, :]
    base = leader_position_m[..., None, None, :] + formation.offsets_m[:, None, :]
    refs = base + shift[..., None, :, :]
    refs[..., formation.leader, :, :] = traj_future_m
    return refs


def attitude_reference(acceleration_mps2: np.ndarray, psi_ref_rad: float, g: float = GRAVITY_MPS2) -> np.ndarray:
    """(..., 3) ``[phi_r, theta_r, psi_r]`` that eq. (1) needs for a reference acceleration (..., 3)."""
    a = np.asarray(acceleration_mps2, dtype=float) + np.array([0.0, 0.0, g])
    norm = np.linalg.norm(a, axis=-1)
    phi, theta = tilt_from_translational(a[..., 0] / norm, a[..., 1] / norm, np.full(norm.shape, psi_ref_rad))
    return np.stack([phi, theta, np.full(norm.shape, psi_ref_rad)], -1)

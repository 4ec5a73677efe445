"""Figures in the style of the paper's section 7 (matplotlib, off-screen, imported lazily).

Every function takes ``EpisodeRecord`` s (``quad_formation_env.metrics``) and returns a
``matplotlib.figure.Figure`` drawn with the Agg canvas: no pyplot, no global backend
change, nothing imported before the first call. ``save_figures`` writes the standard set.

- ``formation_3d``: 3-D formation flight, flown paths against the desired ones, the
  formation drawn at a few instants (Fig. 12).
- ``states_vs_reference``: one quad's positions and attitudes over time against their
  references (Figs. 11 and 13).
- ``relative_errors``: the followers' relative tracking errors, attitude relative to the
  leader's and position relative to ``leader + offset`` (Fig. 14).
- ``inputs``: one quad's applied inputs against the Table 2 limits.
- ``overlay``: several controllers on the same scenario and seed: the leader's position
  against the reference and each controller's position-error norm (Fig. 11's comparison).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from quad_formation_env.metrics import EpisodeRecord
from quad_formation_env.state import ATTITUDE, POSITION

from .formatting import seed_text
from .tables import label as policy_label
from .tables import number

AXES = ("x", "y", "z")
ANGLES = (r"\phi", r"\theta", r"\psi")
"""Mathtext names of the Euler angles."""
INPUTS = ("U1 [N]", "U2 [N m]", "U3 [N m]", "U4 [N m]")


def _figure(width: float, height: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _colors(n: int) -> list:
    from matplotlib import colormaps

    cmap = colormaps["tab10"]
    return [cmap(i % 10) for i in range(n)]


def formation_3d(record: EpisodeRecord, title: str = "3-D formation flight", snapshots: int = 5):
    """Fig. 12: flown paths (solid), desired paths ``p_traj + offset`` (dashed), start (o) and
    end (^) markers, the communication graph drawn at ``snapshots`` instants."""
    fig = _figure(7.0, 6.0)
    ax = fig.add_subplot(projection="3d")
    pos = record.states[..., POSITION]
    n = record.n_quads
    colors = _colors(n)
    for i in range(n):
        label = f"quad_{i}" + (" (leader)" if i == record.leader else "")
        ax.plot(*pos[:, i].T, color=colors[i], lw=1.4, label=label)
        ax.plot(*record.path_positions[:, i].T, color=colors[i], lw=0.8, ls="--")
        ax.scatter(*pos[0, i], color=colors[i], marker="o", s=18)
        ax.scatter(*pos[-1, i], color=colors[i], marker="^", s=24)
    iu, ju = np.nonzero(np.triu(np.asarray(record.adjacency, bool)))
    for k in np.linspace(0, len(pos) - 1, max(snapshots, 0), dtype=int) if snapshots else []:
        for a, b in zip(iu, ju, strict=True):
            ax.plot(*np.stack([pos[k, a], pos[k, b]]).T, color="0.5", lw=0.6)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_title(title)
    ax.legend(loc="upper left", fontsize="small")
    return fig


def states_vs_reference(record: EpisodeRecord, quad: int | None = None, title: str | None = None):
    """Figs. 11 / 13: positions (top row) and attitudes (bottom row) of ``quad`` (default: the
    leader) against the per-agent references; attitudes in degrees."""
    q = record.leader if quad is None else int(quad)
    t = record.times_s
    fig = _figure(11.0, 5.5)
    axes = fig.subplots(2, 3, sharex=True)
    for c, name in enumerate(AXES):
        ax = axes[0, c]
        ax.plot(t, record.states[:, q, POSITION[c]], label="flown")
        ax.plot(t, record.ref_positions[:, q, c], ls="--", label="reference")
        ax.set_ylabel(f"{name} [m]")
    for c, name in enumerate(ANGLES):
        ax = axes[1, c]
        ax.plot(t, np.degrees(record.states[:, q, ATTITUDE[c]]), label="flown")
        ax.plot(t, np.degrees(record.attitude_refs[:, q, c]), ls="--", label="reference")
        ax.set_ylabel(f"${name}$ [deg]")
        ax.set_xlabel("t [s]")
    axes[0, 0].legend(fontsize="small")
    fig.suptitle(title or f"quad_{q}{' (leader)' if q == record.leader else ''}: positions and attitudes")
    return fig


def relative_errors(record: EpisodeRecord, title: str = "relative tracking errors of the followers"):
    """Fig. 14: (a) attitude of each follower minus the leader's, (b) position of each follower
    minus ``p_leader + offset``, per axis, over time."""
    t = record.times_s
    n, lead = record.n_quads, record.leader
    offsets = np.zeros((n, 3)) if record.offsets_m is None else np.asarray(record.offsets_m)
    pos = record.states[..., POSITION]
    att = record.states[..., ATTITUDE]
    fig = _figure(11.0, 5.5)
    axes = fig.subplots(2, 3, sharex=True)
    colors = _colors(n)
    for i in (j for j in range(n) if j != lead):
        d_att = np.degrees(att[:, i] - att[:, lead])
        d_pos = pos[:, i] - pos[:, lead] - offsets[i]
        for c in range(3):
            axes[0, c].plot(t, d_att[:, c], color=colors[i], lw=1.0, label=f"quad_{i}")
            axes[1, c].plot(t, d_pos[:, c], color=colors[i], lw=1.0, label=f"quad_{i}")
    for c in range(3):
        axes[0, c].set_ylabel(f"$\\Delta{ANGLES[c]}$ [deg]")
        axes[1, c].set_ylabel(f"$\\Delta {AXES[c]}$ [m]")
        axes[1, c].set_xlabel("t [s]")
    axes[0, 0].set_title("(a) attitude relative to the leader", loc="left", fontsize="medium")
    axes[1, 0].set_title("(b) position relative to leader + offset", loc="left", fontsize="medium")
    if n > 1:
        axes[0, 2].legend(fontsize="small")
    fig.suptitle(title)
    return fig


def inputs(record: EpisodeRecord, quad: int | None = None, title: str | None = None):
    """Applied inputs ``[U1..U4]`` of ``quad`` (default: the leader) as steps over time, with
    the Table 2 limits dotted."""
    q = record.leader if quad is None else int(quad)
    t = record.times_s
    fig = _figure(11.0, 4.5)
    axes = fig.subplots(1, 4)
    low, high = record.limits.u_low, record.limits.u_high
    for j, ax in enumerate(axes):
        ax.step(t[:-1], record.actions[:, q, j], where="post")
        for bound in (low[j], high[j]):
            ax.axhline(bound, color="0.4", ls=":", lw=0.8)
        ax.set_title(INPUTS[j], fontsize="medium")
        ax.set_xlabel("t [s]")
    fig.suptitle(title or f"quad_{q}: applied inputs")
    return fig


def overlay(records: Mapping[str, EpisodeRecord], quad: int | None = None, title: str | None = None):
    """Several controllers (``{label: record}`` on the same scenario and seed): ``quad``'s
    (default: the leader) x, y, z against the reference, and the position-error norm."""
    if not records:
        raise ValueError("overlay needs at least one record")
    first = next(iter(records.values()))
    q = first.leader if quad is None else int(quad)
    fig = _figure(11.0, 6.0)
    axes = fig.subplots(2, 2, sharex=True).ravel()
    for c in range(3):
        axes[c].plot(first.times_s, first.ref_positions[:, q, c], color="k", ls="--", lw=1.0, label="reference")
        axes[c].set_ylabel(f"{AXES[c]} [m]")
    for (label, rec), color in zip(records.items(), _colors(len(records)), strict=True):
        for c in range(3):
            axes[c].plot(rec.times_s, rec.states[:, q, POSITION[c]], color=color, lw=1.1, label=label)
        err = np.linalg.norm(rec.states[:, q, POSITION] - rec.ref_positions[:, q], axis=-1)
        axes[3].plot(rec.times_s, err, color=color, lw=1.1, label=label)
    axes[3].set_ylabel("||p - r|| [m]")
    for ax in axes[2:]:
        ax.set_xlabel("t [s]")
    axes[0].legend(fontsize="small")
    fig.suptitle(title or f"quad_{q}: controllers compared")
    return fig


def save_figures(record: EpisodeRecord, out_dir: str | Path, prefix: str = "", fmt: str = "png",
                 dpi: int = 120) -> list[Path]:
    """Write ``formation_3d``, ``states``, ``relative_errors`` and ``inputs`` for one record;
    returns the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    figures = {"formation_3d": formation_3d(record), "states": states_vs_reference(record), "inputs": inputs(record)}
    if record.n_quads > 1:
        figures["relative_errors"] = relative_errors(record)
    return [save_figure(fig, out / f"{prefix}{name}.{fmt}", dpi) for name, fig in figures.items()]


def save_overlay(records: Mapping[str, EpisodeRecord], path: str | Path, dpi: int = 120) -> Path:
    """Write ``overlay(records)`` to ``path``."""
    return save_figure(overlay(records), Path(path), dpi)


def save_figure(fig, path: str | Path, dpi: int) -> Path:
    """Write ``fig`` to ``path`` (folders created; atomic: an interrupt leaves no half-written figure);
    returns the path."""
    from .files import atomic_write

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, lambda p: fig.savefig(p, dpi=dpi))
    return path


def labelled(records: Sequence[tuple[str, EpisodeRecord]]) -> dict[str, EpisodeRecord]:
    """``{label: record}`` from pairs, making repeated labels unique (``label #2``...)."""
    out: dict[str, EpisodeRecord] = {}
    for label, rec in records:
        key, k = label, 2
        while key in out:
            key, k = f"{label} #{k}", k + 1
        out[key] = rec
    return out


def write_animation(frames: Sequence[np.ndarray], path: str | Path, fps: float) -> Path:
    """Write ``(H, W, 3)`` uint8 frames to ``path`` (atomic): ``.gif`` (Pillow, no ffmpeg needed) or
    ``.mp4`` (needs the ``imageio-ffmpeg`` or ``av`` package; a clear error otherwise)."""
    import imageio.v3 as iio

    path = Path(path)
    check_animation_path(path)
    if not frames:
        raise ValueError("no frames to write")
    if not fps > 0:
        raise ValueError(f"fps must be > 0, got {fps}")
    from .files import atomic_write

    path.parent.mkdir(parents=True, exist_ok=True)
    stack = np.stack([np.asarray(f, dtype=np.uint8) for f in frames])
    if path.suffix.lower() == ".gif":
        atomic_write(path, lambda p: iio.imwrite(p, stack, extension=".gif", duration=1000.0 / fps, loop=0))
    else:
        atomic_write(path, lambda p: iio.imwrite(p, stack, extension=".mp4", fps=fps))
    return path


def check_animation_path(path: str | Path) -> None:
    """Raise before any work if ``path`` cannot be written: ``ValueError`` for a suffix other
    than .gif / .mp4, ``RuntimeError`` for .mp4 without ffmpeg bindings."""
    suffix = Path(path).suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise ValueError(f"unknown animation format {suffix!r}; use .gif or .mp4")
    if suffix == ".mp4" and not (_has_module("imageio_ffmpeg") or _has_module("av")):
        raise RuntimeError("writing MP4 needs ffmpeg bindings: pip install imageio-ffmpeg (or av); "
                           "GIF output works without them")


def _has_module(name: str) -> bool:
    import importlib.util

    return importlib.util.find_spec(name) is not None


# ---------------------------------------------------------------- study figures (from the JSON dict)


def _iae(data: dict[str, Any], case: str, policy: str) -> tuple[float, float]:
    r = data["results"][case].get(policy)
    if r is None:
        return math.nan, math.nan
    s = r["summary"]["iae"]
    return number(s["mean"]), number(s["std"])


def _log_scale(ax, values: Sequence[float]) -> None:
    v = np.array([x for x in values if math.isfinite(x) and x > 0])
    if len(v) and v.max() / v.min() > 30:
        ax.set_yscale("log")


def plot_sweep(data: dict[str, Any], path: str | Path, dpi: int = 100) -> Path:
    """IAE (mean ± std over seeds) against the plant-effects scale, one line per policy."""
    fig = _figure(6.4, 4.0)
    ax = fig.add_subplot()
    scales, labels, vals = data["settings"]["scales"], [c["label"] for c in data["cases"]], []
    for p in data["policies"]:
        m, s = np.array([_iae(data, lab, p) for lab in labels]).T
        if np.all(np.isnan(m)):
            continue
        ax.errorbar(scales, m, yerr=s, marker="o", capsize=3, label=policy_label(p))
        vals.extend(m)
    _log_scale(ax, vals)
    ax.axvline(1.0, color="0.6", ls=":", lw=1)
    ax.set_xlabel("plant effects scale k (PlantEffects.paper().scaled(k); 1 = paper preset)")
    ax.set_ylabel("IAE (eq. 48)")
    ax.set_title(f"model mismatch sweep, seeds {seed_text(data['seeds'])}")
    ax.legend()
    return save_figure(fig, Path(path), dpi)


def plot_bars(data: dict[str, Any], path: str | Path, dpi: int = 100) -> Path:
    """Grouped bars: IAE (mean, std whiskers) per condition, one bar per policy; n/a where skipped."""
    fig = _figure(8.0, 4.2)
    ax = fig.add_subplot()
    labels = [c["label"] for c in data["cases"]]
    pols = data["policies"]
    width = 0.8 / max(len(pols), 1)
    x = np.arange(len(labels))
    vals = []
    for j, p in enumerate(pols):
        m, s = np.array([_iae(data, lab, p) for lab in labels]).T
        pos = x + (j - (len(pols) - 1) / 2) * width
        ax.bar(pos, np.where(np.isfinite(m), m, np.nan), width, yerr=np.nan_to_num(s), capsize=2, label=policy_label(p))
        for xi, mi in zip(pos, m, strict=True):
            if not math.isfinite(mi):
                ax.text(xi, 0.02, "n/a", ha="center", va="bottom", fontsize=8, transform=ax.get_xaxis_transform())
        vals.extend(m)
    _log_scale(ax, vals)
    ax.set_xticks(x, labels, rotation=15)
    ax.set_ylabel("IAE (eq. 48)")
    ax.set_title(f"{data['kind']}: IAE per condition, seeds {seed_text(data['seeds'])}")
    ax.legend(fontsize="small")
    return save_figure(fig, Path(path), dpi)

"""Draw every scenario preset for the documentation: docs/figures/scenario_<name>.png.

    python scripts/render_scenarios.py [--out docs/figures] [--dpi 90] [--scenarios paper,v]

Each picture shows, in 3D, the leader's reference trajectory over the whole scenario, every
follower's desired path (trajectory + formation offset), the start positions with the
leader marked, and the communication graph at the start. Everything is read from
``quad_formation_env.make_config(name)``: no episode is flown, so the figures are exact and
cheap (a few seconds in all).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def render(name: str, out_dir: Path, dpi: int = 90) -> Path:
    """Write ``scenario_<name>.png`` into ``out_dir`` and return its path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    import quad_formation_env as qf

    cfg = qf.make_config(name)
    f = cfg.formation
    t = np.linspace(0.0, cfg.duration_s, 600)
    path = np.asarray(cfg.trajectory.evaluate(t)[0])  # (T, 3) [m]
    start = np.asarray(f.initial_positions_m)  # (N, 3) [m]
    offsets = np.asarray(f.offsets_m)
    fig = plt.figure(figsize=(6.4, 4.8))
    ax = fig.add_subplot(projection="3d")
    for i in range(cfg.n_quads):
        if i == f.leader:
            continue
        p = path + offsets[i]
        ax.plot(p[:, 0], p[:, 1], p[:, 2], lw=0.8, color="0.65")
    ax.plot(path[:, 0], path[:, 1], path[:, 2], lw=2.0, color="C3", label="leader reference")
    if f.adjacency is not None:
        for i, j in zip(*np.nonzero(np.triu(f.adjacency)), strict=True):
            ax.plot(*zip(start[i], start[j], strict=True), color="C0", lw=0.8, ls="--")
    followers = [i for i in range(cfg.n_quads) if i != f.leader]
    if followers:
        ax.scatter(*start[followers].T, color="C0", s=25, label="followers (start)")
    ax.scatter(*start[f.leader], color="C3", s=60, marker="*", label=f"leader quad_{f.leader} (start)")
    for i in range(cfg.n_quads):
        ax.text(*start[i], f" {i}", fontsize=7)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    traj = type(cfg.trajectory).__name__
    ax.set_title(f"{name}: {cfg.n_quads} quad{'s' if cfg.n_quads > 1 else ''}, {f.name} formation, {traj}, "
                 f"{cfg.duration_s:g} s", fontsize=9)
    ax.legend(loc="upper left", fontsize=7)
    out_dir.mkdir(parents=True, exist_ok=True)
    out = out_dir / f"scenario_{name}.png"
    fig.tight_layout()
    fig.savefig(out, dpi=dpi)
    plt.close(fig)
    return out


def main(argv: list[str] | None = None) -> int:
    import quad_formation_env as qf

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "figures", help="output folder")
    parser.add_argument("--dpi", type=int, default=90)
    parser.add_argument("--scenarios", default=",".join(qf.SCENARIOS), help="comma-separated preset names")
    args = parser.parse_args(argv)
    names = [s for s in args.scenarios.split(",") if s]
    unknown = [s for s in names if s not in qf.SCENARIOS]
    if unknown:
        print(f"error: unknown scenario(s) {unknown}; valid: {sorted(qf.SCENARIOS)}", file=sys.stderr)
        return 2
    for name in names:
        print(render(name, args.out, args.dpi))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""``python -m quad_formation_env``: what the environment is, its layouts, and a conformance check.

    python -m quad_formation_env                      # version, scenarios, Gymnasium ids, spaces
    python -m quad_formation_env layout [--scenario paper] [--n-quads N] [--preview-steps H]
                                                      # observation index table, 12-state order, infos
    python -m quad_formation_env check [--scenario paper]
                                                      # PettingZoo parallel_api_test + Gymnasium check_env
    python -m quad_formation_env warmup [--groups env,mpc,...] [--workers N]
                                                      # compile every kernel ahead of time

``warmup`` compiles the numba kernels into numba's on-disk cache (``__pycache__`` next to the
sources, or ``NUMBA_CACHE_DIR``) so that no later process compiles them: the simulator's in
each action mode (``env``, ``translational``), the vector env's parallel ones (``vector``) and,
when the ``agents`` package is importable, the controllers' (``mpc``, ``rnn``, ``pid``, ``rl``);
one line per group, then the total. Run it where the cache will be used (the same numba version,
CPU and sources), e.g. as a step of a container image build or to fill a CI cache. ``--workers N``
compiles the groups in N processes (default: one per core).

Bad arguments print one line and exit with code 2.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence

from . import __version__, warmup
from .config import ANY_N_SCENARIOS, SCENARIOS, make_config
from .observations import ObservationLayout
from .rewards import CRASH_REASONS, INFO_REWARD_KEYS
from .state import STATE_NAMES

PROG = "python -m quad_formation_env"

PART_MEANINGS = {
    "state": "own state, in the 12-state order below",
    "ref_position": "own reference position r_i(k) [m] (Remark 1)",
    "ref_velocity": "reference velocity [m/s]",
    "ref_acceleration": "reference acceleration [m/s^2]",
    "position_error": "r_i(k) - p_i(k) [m]",
    "preview": "r_i(k+j) - p_i(k), j = 1..H [m], 3 per step",
    "attitude_ref": "(phi_r, theta_r, psi_r) from eq. (1) [rad]",
    "neighbor_rel_position": "p_r - p_i of every other quad in index order, 0 beyond D_com [m], 3 per quad",
    "neighbor_rel_velocity": "v_r - v_i of every other quad, 0 beyond D_com [m/s], 3 per quad",
    "neighbor_mask": "1 if that quad is within D_com, else 0",
    "leader_flag": "1 for the leader",
    "offset": "formation offset from the leader [m]",
    "time_left": "fraction of the scenario still to fly",
}
"""One line per observation part (``ObservationLayout.sizes`` order)."""

STATE_UNITS = ("m", "m/s", "m", "m/s", "m", "m/s", "rad", "rad/s", "rad", "rad/s", "rad", "rad/s")


def observation_table(layout: ObservationLayout) -> str:
    """Markdown table ``| index | part | meaning |`` of one agent's observation vector."""
    rows = ["| index | part | meaning |", "|---|---|---|"]
    for name, sl in layout.slices.items():
        if sl.stop == sl.start:
            continue
        span = f"{sl.start}" if sl.stop - sl.start == 1 else f"{sl.start}-{sl.stop - 1}"
        rows.append(f"| {span} | `{name}` | {PART_MEANINGS[name]} |")
    return "\n".join(rows)


def state_table() -> str:
    """Markdown table of the 12-state order (paper order: x^zeta then x^eta)."""
    rows = ["| index | " + " | ".join(str(i) for i in range(len(STATE_NAMES))) + " |",
            "|---" * (len(STATE_NAMES) + 1) + "|",
            "| state | " + " | ".join(STATE_NAMES) + " |",
            "| unit | " + " | ".join(STATE_UNITS) + " |"]
    return "\n".join(rows)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2 (argparse prints usage + message)
        self.exit(2, f"{self.prog}: error: {message}\n")


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog=PROG, description="The quad-formation environment: summary, layouts, conformance check.")
    p.add_argument("--version", action="version", version=f"quad-formation {__version__}")
    sub = p.add_subparsers(dest="command", metavar="{info,layout,check,warmup}", parser_class=_Parser)
    sub.add_parser("info", help="version, scenarios, Gymnasium ids, spaces of the paper preset (default)")
    lay = sub.add_parser("layout", help="observation index table, 12-state order, info keys and crash codes")
    chk = sub.add_parser("check", help="run PettingZoo's parallel_api_test and Gymnasium's check_env")
    for q in (lay, chk):
        q.add_argument("--scenario", default="paper", choices=sorted(SCENARIOS), metavar="NAME",
                       help=f"scenario preset: {', '.join(sorted(SCENARIOS))} (default: paper)")
    lay.add_argument("--n-quads", type=int, default=None, metavar="N",
                     help=f"team size (scenarios {', '.join(ANY_N_SCENARIOS)} take any N)")
    lay.add_argument("--preview-steps", type=int, default=None, metavar="H", help="reference preview length")
    names = ", ".join(warmup.groups())
    wu = sub.add_parser("warmup", help="compile every kernel ahead of time (container images, CI caches)",
                        description="Compile the numba kernels into numba's on-disk cache, so that no later "
                                    "process compiles them (run it where the cache is used: same numba version, "
                                    f"CPU and sources). Groups here: {names}.")
    wu.add_argument("--groups", type=_group_list, default=None, metavar="A,B",
                    help=f"comma-separated groups (default: all of {names})")
    wu.add_argument("--workers", type=int, default=None, metavar="N",
                    help="compile the groups in N processes (default: one per core; 1: in this process)")
    wu.add_argument("--no-total", action="store_true", help=argparse.SUPPRESS)
    return p


def _group_list(text: str) -> list[str]:
    valid = warmup.groups()
    names = [t.strip() for t in text.split(",") if t.strip()]
    bad = [n for n in names if n not in valid]
    if bad or not names:
        raise argparse.ArgumentTypeError(f"unknown group {bad or text!r}; valid: {', '.join(valid)}")
    return names


def _warmup(args: argparse.Namespace) -> None:
    names = list(warmup.groups()) if args.groups is None else args.groups
    workers = args.workers if args.workers is not None else (os.cpu_count() or 1)
    if workers < 1:
        raise ValueError(f"--workers must be >= 1, got {workers}")
    seconds = warmup.warm_up(names, workers, log=lambda line: print(line, flush=True))
    if not args.no_total:
        print(f"compiled {len(names)} groups ({', '.join(names)}) in {seconds:.1f} s", flush=True)


def _info() -> None:
    cfg = make_config("paper")
    from .core import action_bounds

    low, high, names = action_bounds(cfg)
    print(f"quad-formation {__version__}: PettingZoo ParallelEnv 'quad_formation_v0' + Gymnasium ids")
    print(f"scenarios: {', '.join(SCENARIOS)} (any N: {', '.join(ANY_N_SCENARIOS)})")
    print("Gymnasium: QuadFormation-v0 (team, actions in [-1, 1]), QuadTracking-v0 (one quad); "
          "gymnasium.make('quad_formation_env:QuadFormation-v0') imports the package itself")
    print(f"paper preset: agents {cfg.agents[0]} ... {cfg.agents[-1]} (leader quad_{cfg.formation.leader}), "
          f"{cfg.n_steps} control steps of {cfg.control_dt_s:g} s")
    print(f"action [{', '.join(names)}]: low {low.tolist()}, high {high.tolist()} "
          "(parallel_env(normalized_actions=True): [-1, 1])")
    print(f"observation: float32 ({ObservationLayout(cfg.n_quads, cfg.preview_steps).size},); "
          f"see '{PROG} layout'")


def _layout(args: argparse.Namespace) -> None:
    kw = {} if args.n_quads is None else {"n_quads": args.n_quads}
    if args.preview_steps is not None:
        kw["preview_steps"] = args.preview_steps
    cfg = make_config(args.scenario, **kw)
    layout = ObservationLayout(cfg.n_quads, cfg.preview_steps)
    print(f"## Observation of one agent: scenario {args.scenario!r}, N = {cfg.n_quads}, H = {cfg.preview_steps}, "
          f"size {layout.size}\n")
    print(observation_table(layout))
    print("\n## 12-state order\n")
    print(state_table())
    print(f"\n## infos[agent] (numeric only)\n\n{', '.join(INFO_REWARD_KEYS)}, applied_action (4,), action_clipped, "
          "collisions, comm_losses, violations, crash_reason, time_s, ref_position (3,), path_position (3,), "
          "attitude_ref (3,)")
    codes = ", ".join(f"{i} = {name or 'none'}" for i, name in enumerate(CRASH_REASONS))
    print(f"\ncrash_reason codes (quad_formation_env.CRASH_REASONS): {codes}")


def _check(args: argparse.Namespace) -> None:
    import gymnasium
    from gymnasium.utils.env_checker import check_env
    from pettingzoo.test import parallel_api_test

    from . import parallel_env

    parallel_api_test(parallel_env(args.scenario, max_cycles=20), num_cycles=20)
    env_id = "QuadTracking-v0" if make_config(args.scenario).n_quads == 1 else "QuadFormation-v0"
    env = gymnasium.make(env_id, scenario=args.scenario).unwrapped
    check_env(env, skip_render_check=True)
    print(f"ok: PettingZoo parallel_api_test and Gymnasium check_env ({env_id}) pass on {args.scenario!r}")


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        if args.command == "layout":
            _layout(args)
        elif args.command == "check":
            _check(args)
        elif args.command == "warmup":
            _warmup(args)
        else:
            _info()
    except (TypeError, ValueError) as e:
        print(f"{PROG}: error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())

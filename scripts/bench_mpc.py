"""Benchmark section "mpc": team control CPU time per 0.25 s of simulated time, and the DE against scipy.

Run through the driver, ``python scripts/benchmark.py mpc [--json PATH] [--repeats 7]``, or
standalone, ``python scripts/bench_mpc.py [--json PATH]``. Figures (after a warm-up; medians):

- ``period_cpu_ms[name]``: for each MPC of ``CONTROLLERS`` (conventional and RNN-DE-MPC, over the
  built-in attitude loop and over the 20 Hz rotational DE-MPC), the process CPU time
  (``time.process_time``) of ``act`` for the whole 5-quad team summed over one translational
  period (0.25 s of simulated time: one ``act`` at 4 Hz, five at 20 Hz), i.e. every solve of both
  loops; replaying the observations of a flight of the ``paper`` scenario (so warm starts and
  compensation evolve as in flight). ``period_wall_ms``: the same in wall clock (on a loaded
  shared machine it includes time the process waited for a core).
- ``cost_call_us`` / ``de_overhead_us``: one compiled cost evaluation of the 5 x 50 translational
  population, and the DE's own kernels of one generation on it (``trials_nb`` + ``select_nb``,
  process CPU time).
- ``scipy_ratio``: one agent's translational problem (taken from the same flight) solved by
  ``agents.de.minimize`` (adaptive, NP = 50, 50 generations, cold start) and by
  ``scipy.optimize.differential_evolution`` (``vectorized=True``, ``updating="deferred"``,
  the same 50 individuals from the same uniform initial population, ``maxiter=50``,
  ``polish=False``, ``tol=0``) on the same compiled cost: median scipy time / median ours
  (``scipy_ratio_cpu`` in CPU time). ``ours_cost`` / ``scipy_cost``: median final costs.
- ``gap`` (with ``--gap``; ``--gap-only`` skips the rest): the DE's optimality gap. The MPC problems the
  policies hand to the DE in closed loop (``GAP_CONTROLLERS``: ``mpc``'s translational problems, ``mpc/fast``'s
  translational and rotational ones; paper scenario, seeds 0, 1, every few control steps, ``--gap-problems``
  per subsystem) are solved one by one with ``agents.de.minimize`` (the shipped settings and warm-start seeds)
  and with the exact-solver reference (``agents.mpc.reference.ExactSolver``: IPOPT from the DE's best, the
  warm-start seeds and two random points). Both solutions are scored by the same compiled cost; the gap of a
  problem is ``(J_DE - J_best) / J_best``, ``J_best`` the best either found. Reported per group: median and
  95th percentile of the gap, the share of problems over 1 %, the share whose best lies in another basin
  than IPOPT reaches from the DE's best (``other_basin``), and ``time_ratio``, the median time of the
  reference's IPOPT runs over the DE's (process CPU). Without CasADi the section is skipped with one line.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
import warnings
from pathlib import Path

import numpy as np

STEPS_DEFAULT = 24
PROBLEMS_DEFAULT = 8
CONTROLLERS = ("mpc", "mpc/fast", "rnn_mpc", "rnn_mpc/fast")
"""Presets timed per 0.25 s (``agents.presets``)."""
GAP_CONTROLLERS = ("mpc", "mpc/fast")
"""Presets whose closed-loop problems the gap section records."""
GAP_PROBLEMS_DEFAULT = 300
GAP_SEEDS = (0, 1)


def add_arguments(parser) -> None:
    parser.add_argument("--mpc-steps", type=int, default=STEPS_DEFAULT,
                        help="translational periods (0.25 s each) per timed repeat")
    parser.add_argument("--mpc-problems", type=int, default=PROBLEMS_DEFAULT,
                        help="translational problems for the scipy comparison")
    parser.add_argument("--gap", action="store_true",
                        help="also measure the DE's optimality gap to the exact-solver reference (needs casadi: "
                             "pip install 'quad-formation[solvers]')")
    parser.add_argument("--gap-only", action="store_true", help="only the optimality-gap section (implies --gap)")
    parser.add_argument("--gap-problems", type=int, default=GAP_PROBLEMS_DEFAULT,
                        help="closed-loop MPC problems per controller and subsystem for --gap")


def _record_flight(env, policy, n_steps: int, seed: int):
    """Fly the MPC ``n_steps`` steps; return the observation dicts and one-agent translational problems."""
    obs, _ = env.reset(seed=seed)
    policy.reset(seed=seed)
    observations, problems = [], []
    for _ in range(n_steps):
        observations.append({a: o.copy() for a, o in obs.items()})
        actions = policy.act(obs)
        cost, low, high, _ = policy.last_problem["translational"]
        problems.append((cost.subset([0]), low[:1].copy(), high[:1].copy()))
        obs, *_ = env.step(actions)
        if not env.agents:
            break
    return observations, problems


def _time_team(policy, observations, seed: int, per_period: int = 1) -> tuple[list[float], list[float]]:
    """Wall and CPU seconds of ``act`` summed over each block of ``per_period`` replayed steps."""
    policy.reset(seed=seed)
    wall, cpu = [], []
    for obs in observations:
        t0, c0 = time.perf_counter(), time.process_time()
        policy.act(obs)
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    n = len(wall) // per_period * per_period
    return ([sum(wall[i:i + per_period]) for i in range(0, n, per_period)],
            [sum(cpu[i:i + per_period]) for i in range(0, n, per_period)])


def _time_controller(name: str, periods: int, repeats: int) -> dict:
    """CPU / wall ms per 0.25 s of one controller of the registry (median over periods and repeats)."""
    from agents.presets import make_env, make_policy, resolve

    env = make_env(name, "paper")
    policy = make_policy(name, env.public_config)
    spp = int(round(env.public_config.control_hz / 4.0))
    _record_flight(env, policy, 2 * spp, seed=0)  # warm-up: compile and load every kernel
    observations, _ = _record_flight(env, policy, periods * spp, seed=0)
    env.close()
    wall, cpu = [], []
    for r in range(repeats):
        w, c = _time_team(policy, observations, seed=r, per_period=spp)
        wall += w
        cpu += c
    return {"cpu_ms": 1e3 * statistics.median(cpu), "wall_ms": 1e3 * statistics.median(wall),
            "wall_ms_p90": 1e3 * float(np.percentile(wall, 90)), "steps_per_period": spp,
            "loops": resolve(name).loops()}


def _solve_ours(problem, config, rng, init_pop):
    from agents import de

    cost, low, high = problem
    t0, c0 = time.perf_counter(), time.process_time()
    res = de.minimize(cost, low, high, rng, config, init=init_pop[None])
    return time.perf_counter() - t0, time.process_time() - c0, float(res.cost[0])


def _solve_scipy(problem, config, rng, init_pop):
    from scipy.optimize import differential_evolution

    cost, low, high = problem

    def f(x):  # vectorized: x (D, S) -> (S,)
        return cost(np.ascontiguousarray(x.T)[None])[0]

    t0, c0 = time.perf_counter(), time.process_time()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = differential_evolution(f, list(zip(low[0], high[0], strict=True)), maxiter=config.generations,
                                     init=init_pop, polish=False, tol=0.0, atol=0.0, vectorized=True,
                                     updating="deferred", rng=rng)
    return time.perf_counter() - t0, time.process_time() - c0, float(res.fun)


def _record_problems(name: str, n_problems: int, seeds=GAP_SEEDS) -> dict[str, list[tuple]]:
    """One-agent problems ``(cost, low, high, init, de_config)`` the DE got in closed loop, per subsystem:
    ``name`` flown over ``seeds`` (whole episodes of the paper scenario), every ``stride``-th solve kept so
    that about ``n_problems`` spread over the episodes."""
    from agents.presets import make_env, make_policy

    env = make_env(name, "paper")
    policy = make_policy(name, env.public_config)
    n_steps = int(round(env.public_config.duration_s * env.public_config.control_hz))
    spp = policy.spp
    solves = {"translational": n_steps // spp * len(seeds) * 5}
    if "rotational" in [k.value for k in policy.solvers]:
        solves["rotational"] = n_steps * len(seeds) * 5
    stride = {k: max(1, v // max(1, n_problems)) for k, v in solves.items()}
    out: dict[str, list[tuple]] = {k: [] for k in solves}
    count = dict.fromkeys(solves, 0)
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        policy.reset(seed=seed)
        seen = {k: None for k in solves}
        while env.agents:
            actions = policy.act(obs)
            for key, (cost, low, high, init) in policy.last_problem.items():
                sub = key.value
                if seen[sub] is cost:  # this subsystem did not solve this step
                    continue
                seen[sub] = cost
                cfg = policy.solvers[key].de_config
                for r in range(cost.x0.shape[0]):
                    if count[sub] % stride[sub] == 0 and len(out[sub]) < n_problems:
                        out[sub].append((cost.subset([r]), low[r:r + 1].copy(), high[r:r + 1].copy(),
                                         None if init is None else init[r:r + 1].copy(), cfg))
                    count[sub] += 1
            obs, *_ = env.step(actions)
    env.close()
    return out


def _gap(n_problems: int) -> dict:
    """The optimality-gap figures (module docstring); ``{"skipped": reason}`` without CasADi."""
    from agents import de

    try:
        from agents.mpc.reference import ExactSolver, MissingSolverError

        solver = ExactSolver(n_random=2, seed=0)
    except MissingSolverError as e:
        return {"skipped": str(e)}
    groups = {}
    for name in GAP_CONTROLLERS:
        for sub, problems in _record_problems(name, n_problems).items():
            de_cost, best_cost, t_de, t_ref, other = [], [], [], [], 0
            for i, (cost, low, high, init, cfg) in enumerate(problems):
                rng = np.random.default_rng(i)
                if i == 0:  # first calls: the DE's compiled loop, the NLP's construction
                    solver.solve(cost, low, high, de.minimize(cost, low, high, rng, cfg, init=init).x[:, None])
                c0 = time.process_time()
                res = de.minimize(cost, low, high, rng, cfg, init=init)
                c1 = time.process_time()
                seeds = res.x[:, None] if init is None else np.concatenate([res.x[:, None], init], axis=1)
                out = solver.solve(cost, low, high, seeds)
                c2 = time.process_time()
                de_cost.append(float(res.cost[0]))
                best_cost.append(min(float(res.cost[0]), float(out["cost"][0])))
                other += int(out["cost"][0] < out["solution_costs"][0, 0] - 1e-6 * abs(out["cost"][0]))
                t_de.append(c1 - c0)
                t_ref.append(c2 - c1)
            d, b = np.array(de_cost), np.array(best_cost)
            gap = (d - b) / np.maximum(np.abs(b), 1e-12)
            groups[f"{name} {sub}"] = {
                "problems": len(d), "gap_median": float(np.median(gap)), "gap_p95": float(np.percentile(gap, 95)),
                "gap_max": float(gap.max()), "over_1pct": float(np.mean(gap > 0.01)),
                "other_basin": other / max(1, len(d)),
                "de_ms": 1e3 * statistics.median(t_de), "reference_ms": 1e3 * statistics.median(t_ref),
                "time_ratio": statistics.median(t_ref) / statistics.median(t_de),
                "de_cost_median": float(np.median(d)),
            }
    return {"groups": groups, "starts": "DE best, warm-start seeds, 2 random", "seeds": list(GAP_SEEDS)}


def _gap_rows(gap: dict) -> list[tuple[str, str]]:
    if "skipped" in gap:
        return [("optimality gap (exact-solver reference): skipped", gap["skipped"])]
    out = []
    for name, g in gap["groups"].items():
        out += [(f"DE optimality gap, {name} ({g['problems']} closed-loop problems): median / p95 / max",
                 f"{100 * g['gap_median']:.3g} / {100 * g['gap_p95']:.3g} / {100 * g['gap_max']:.3g} %"),
                ("  problems with a gap over 1 % / best not reached by IPOPT from the DE's best (another basin)",
                 f"{100 * g['over_1pct']:.1f} / {100 * g['other_basin']:.1f} %"),
                ("  time per problem: DE / IPOPT multi-start (CPU; ratio)",
                 f"{g['de_ms']:.2f} / {g['reference_ms']:.2f} ms ({g['time_ratio']:.1f}x)")]
    return out


def run(args) -> dict:
    import quad_formation_env as qfe
    from agents.presets import resolve

    gap = _gap(getattr(args, "gap_problems", GAP_PROBLEMS_DEFAULT)) if (
        getattr(args, "gap", False) or getattr(args, "gap_only", False)) else None
    if getattr(args, "gap_only", False):
        return {"gap": gap}
    steps = getattr(args, "mpc_steps", STEPS_DEFAULT)
    n_prob = getattr(args, "mpc_problems", PROBLEMS_DEFAULT)
    repeats = max(1, int(getattr(args, "repeats", 7)))
    controllers = CONTROLLERS
    if getattr(args, "quick", False):
        steps, n_prob, repeats, controllers = 4, 2, 1, ("mpc", "mpc/fast")
    timed = {name: _time_controller(name, steps, repeats) for name in controllers}

    mpc = resolve("mpc")
    env = qfe.parallel_env(scenario="paper", **mpc.env_overrides())
    policy = mpc(env.public_config)
    _record_flight(env, policy, 2, seed=0)  # warm-up
    observations, problems = _record_flight(env, policy, steps, seed=0)
    env.close()

    # one generation's parts: the compiled cost on the 5 x 50 population, the rest of the DE
    policy.reset(seed=0)
    policy.act(observations[-1])
    cost5, low5, high5, _ = policy.last_problem["translational"]
    pop = np.ascontiguousarray(np.random.default_rng(0).uniform(low5[:, None], high5[:, None], (5, 50, low5.shape[1])))
    cost5(pop)
    t_cost = []
    for _ in range(200):
        t0 = time.process_time()
        cost5(pop)
        t_cost.append(time.process_time() - t0)
    from agents import de

    class _Keep:  # the translational cost, keeping the DE state its compiled loop receives
        def __call__(self, x):
            return cost5(x)

        def evolve(self, st, n_gen):
            self.st = st
            return cost5.evolve(st, n_gen)

    keep = _Keep()
    de.minimize(keep, low5, high5, np.random.default_rng(0), policy.solvers["translational"].de_config)
    st, trial = keep.st, np.empty_like(keep.st.pop)
    de.trials_nb(st, trial)
    trial_costs = cost5(trial)
    t_de = []
    for r in range(200):
        t0 = time.process_time()
        de.trials_nb(st, trial)
        de.select_nb(st, trial, trial_costs, 1 + r % 40)
        t_de.append(time.process_time() - t0)
    cost_us = 1e6 * statistics.median(t_cost)
    de_over_us = 1e6 * statistics.median(t_de)

    # our DE vs scipy's on one agent's translational problems, same budget and initial population
    cfg = policy.solvers["translational"].de_config
    ours_t, ours_cpu, ours_c, sp_t, sp_cpu, sp_c = [], [], [], [], [], []
    picks = np.linspace(0, len(problems) - 1, min(n_prob, len(problems))).round().astype(int)
    lo0, hi0 = problems[0][1][0], problems[0][2][0]
    warm = np.random.default_rng(0).uniform(lo0, hi0, (cfg.pop_size, lo0.size))
    _solve_ours(problems[0], cfg, np.random.default_rng(0), warm)  # warm-up (first-call costs)
    _solve_scipy(problems[0], cfg, np.random.default_rng(0), warm)
    for r in range(repeats):
        for i in picks:
            prob = problems[i]
            rng = np.random.default_rng(1000 * r + int(i))
            init = rng.uniform(prob[1][0], prob[2][0], (cfg.pop_size, prob[1].shape[1]))
            t, tc, c = _solve_ours(prob, cfg, np.random.default_rng(r), init)
            ours_t.append(t)
            ours_cpu.append(tc)
            ours_c.append(c)
            t, tc, c = _solve_scipy(prob, cfg, np.random.default_rng(r), init)
            sp_t.append(t)
            sp_cpu.append(tc)
            sp_c.append(c)
    ours_ms, scipy_ms = 1e3 * statistics.median(ours_t), 1e3 * statistics.median(sp_t)
    return {
        "period_cpu_ms": {k: v["cpu_ms"] for k, v in timed.items()},
        "period_wall_ms": {k: v["wall_ms"] for k, v in timed.items()},
        "period_wall_ms_p90": {k: v["wall_ms_p90"] for k, v in timed.items()},
        "loops": {k: v["loops"] for k, v in timed.items()},
        "cost_call_us": cost_us,
        "de_overhead_us": de_over_us,
        "ours_problem_ms": ours_ms,
        "scipy_problem_ms": scipy_ms,
        "scipy_ratio": scipy_ms / ours_ms,
        "scipy_ratio_cpu": statistics.median(sp_cpu) / statistics.median(ours_cpu),
        "ours_cost": statistics.median(ours_c),
        "scipy_cost": statistics.median(sp_c),
        "ours_cost_le_scipy_fraction": float(np.mean(np.array(ours_c) <= np.array(sp_c) + 1e-12)),
        "settings": {"n_quads": 5, "pop_size": cfg.pop_size, "generations": cfg.generations,
                     "strategy": cfg.strategy, "periods": steps, "repeats": repeats,
                     "problems": len(picks)},
        **({"gap": gap} if gap is not None else {}),
    }


def rows(result: dict) -> list[tuple[str, str]]:
    gap = _gap_rows(result["gap"]) if result.get("gap") is not None else []
    if "settings" not in result:
        return gap
    s = result["settings"]
    out = []
    for name, cpu in result["period_cpu_ms"].items():
        out += [(f"{name}: team control CPU per 0.25 s simulated ({result['loops'][name]})", f"{cpu:.2f} ms"),
                (f"  {name}: same, wall (median / 90th percentile)",
                 f"{result['period_wall_ms'][name]:.2f} / {result['period_wall_ms_p90'][name]:.2f} ms")]
    return out + [
        ("  compiled cost, 5 x 50 translational candidates (CPU)", f"{result['cost_call_us']:.1f} us"),
        ("  DE kernels of one generation (trials + selection, CPU)", f"{result['de_overhead_us']:.1f} us"),
        ("one agent's translational problem, agents.de", f"{result['ours_problem_ms']:.2f} ms"),
        ("  same problem, scipy differential_evolution", f"{result['scipy_problem_ms']:.2f} ms"),
        ("  scipy / ours (time, equal budget)", f"{result['scipy_ratio']:.1f}x wall, "
                                                 f"{result['scipy_ratio_cpu']:.1f}x CPU"),
        ("  median final cost: ours / scipy", f"{result['ours_cost']:.4g} / {result['scipy_cost']:.4g}"),
        ("  problems where ours <= scipy", f"{100 * result['ours_cost_le_scipy_fraction']:.0f} %"),
        ("settings", f"translational NP={s['pop_size']} NC={s['generations']} {s['strategy']}, {s['periods']} "
                     f"periods x {s['repeats']} repeats, {s['problems']} problems"),
    ] + gap


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", type=Path)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--quick", action="store_true")
    add_arguments(parser)
    args = parser.parse_args(argv)
    result = run(args)
    for key, value in rows(result):
        print(f"{key:<100} {value}")
    if args.json:
        args.json.write_text(json.dumps(result, indent=2, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())

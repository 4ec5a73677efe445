"""The exact-solver reference of the MPC (CasADi + IPOPT): its cost is the compiled one, it solves no worse
than the DE, its harness-only presets build; without CasADi one line names the extra."""

from __future__ import annotations

import sys

import numpy as np
import pytest

import agents
from agents import de
from agents.presets import PRESETS, resolve

EXACT = ("mpc/exact", "mpc/fast-exact")


@pytest.fixture(scope="module")
def ca():
    return pytest.importorskip("casadi")


@pytest.fixture(scope="module")
def problems():
    """``{subsystem: (cost, low, high, init, de_config)}`` handed to the DE after a few steps of mpc/fast."""
    env = agents.make_env("mpc/fast", duration_s=2.0)
    policy = agents.make_policy("mpc/fast", env.public_config)
    obs, _ = env.reset(seed=3)
    policy.reset(seed=3)
    for _ in range(11):
        obs, *_ = env.step(policy.act(obs))
    env.close()
    return {k.value: (*p, policy.solvers[k].de_config) for k, p in policy.last_problem.items()}


def _casadi_cost(ca, cost):
    from agents.mpc.reference import cost_expression, n_parameters

    m, dim = cost.nb_pos.shape[1], 3 * int(cost.w[1])
    z, p = ca.SX.sym("z", dim), ca.SX.sym("p", n_parameters(cost.hp, m))
    expr = cost_expression(ca, z, p, cost.kind, cost.w, cost.xlim, cost.ulim, cost.dulim, cost.params, cost.h,
                           cost.n_sub, m)
    return ca.Function("cost", [z, p], [expr])


@pytest.mark.parametrize("subsystem", ["translational", "rotational"])
def test_the_casadi_cost_is_the_compiled_cost(ca, problems, subsystem):
    from agents.mpc.reference import problem_parameters

    cost, low, high, _, _ = problems[subsystem]
    f = _casadi_cost(ca, cost)
    rng = np.random.default_rng(0)
    pop = rng.uniform(low[:, None], high[:, None], (low.shape[0], 30, low.shape[1]))
    if subsystem == "translational":  # candidates off the box and the tilt disc: input penalties on
        pop[:, :5] *= 1.3
    want = cost(np.ascontiguousarray(pop))
    for r in range(low.shape[0]):
        par = problem_parameters(cost, r)
        got = np.array([float(f(x, par)) for x in pop[r]])
        np.testing.assert_allclose(got, want[r], rtol=1e-9, atol=1e-9)


def test_the_casadi_cost_has_the_neighbour_terms(ca, problems):
    from agents.mpc.reference import problem_parameters

    cost, low, high, _, _ = problems["translational"]
    near = cost.subset([0])
    near.nb_pos[:] = near.x0[0, [0, 2, 4]] + np.array([0.3, 0.0, 0.0])  # one neighbour inside D_safe ...
    near.nb_pos[0, 1:] += 50.0  # ... the others beyond D_com
    near.coll[:], near.comm[:] = 1.0, 1.0
    f = _casadi_cost(ca, near)
    pop = np.random.default_rng(1).uniform(low[:1, None], high[:1, None], (1, 20, low.shape[1]))
    want, pen = near(pop), near.last_penalty
    assert np.all(pen > 1e3)  # the L(k) terms are active
    par = problem_parameters(near, 0)
    np.testing.assert_allclose([float(f(x, par)) for x in pop[0]], want[0], rtol=1e-9)


@pytest.mark.parametrize("subsystem", ["translational", "rotational"])
def test_the_exact_solver_is_no_worse_than_the_de(ca, problems, subsystem):
    from agents.mpc.reference import ExactSolver

    cost, low, high, init, cfg = problems[subsystem]
    res = de.minimize(cost, low, high, np.random.default_rng(0), cfg, init=init)
    out = ExactSolver(n_random=1).solve(cost, low, high, np.concatenate([res.x[:, None], init], axis=1))
    assert np.all(out["cost"] <= res.cost + 1e-12)
    np.testing.assert_allclose(cost(out["x"][:, None])[:, 0], out["cost"])
    assert np.all(np.isfinite(out["nlp_cost"]))


@pytest.mark.parametrize("name", EXACT)
def test_the_exact_presets_are_harness_only_and_fly(ca, name):
    p = PRESETS[name]
    assert p.harness_only and p.requires == ("casadi",)
    assert name not in [q.name for q in agents.presets.public_presets()]
    env = agents.make_env(name, duration_s=0.5)
    policy = resolve(name).build(env.public_config)
    obs, _ = env.reset(seed=0)
    policy.reset(seed=0)
    assert set(policy.act(obs)) == set(env.agents)
    assert policy.exact.n_nlp_solves > 0
    env.close()


def test_without_casadi_one_line_names_the_extra(monkeypatch, capsys, tmp_path):
    from agents.cli import main as cli_main
    from agents.mpc.reference import MissingSolverError, casadi_module

    monkeypatch.setitem(sys.modules, "casadi", None)  # import casadi -> ImportError
    with pytest.raises(MissingSolverError, match=r"pip install 'quad-formation\[solvers\]'"):
        casadi_module()
    assert cli_main(["evaluate", "--policy", "mpc/exact", "--seeds", "0", "--duration", "0.5", "--quiet",
                     "--no-plots", "--workers", "1", "--out", str(tmp_path / "out")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "quad-formation[solvers]" in err[0], err

"""MPC: Table 3 defaults, the compiled cost against a plain reference, the policy contract."""

from __future__ import annotations

import math

import numpy as np
import pytest

import agents.mpc as mpc_mod
from agents import de
from agents.mpc import MPCConfig, SubsystemSettings, move_scale
from agents.mpc.cost import SubsystemCost, settings_vector
from agents.mpc.settings import hierarchy_config, lqr_terminal, resolve_settings, tilt_lag_weight
from agents.predictors import NominalPredictor
from agents.presets import resolve
from quad_formation_env.config import make_config
from quad_formation_env.observations import ObservationLayout

ConventionalMPC, FastMPC, PaperMPC = resolve("mpc"), resolve("mpc/fast"), resolve("mpc/paper")

T = 0.25


@pytest.fixture(scope="module")
def config():
    return make_config("paper").public()


# ---------------------------------------------------------------- configuration


def test_defaults_are_table_3(config):
    m = MPCConfig()
    t, r = m.translational, m.rotational
    assert (t.pop_size, t.generations, t.horizon, t.control_horizon) == (50, 50, 3, 2)
    assert (t.hz, r.hz, r.horizon, r.control_horizon, r.pop_size, r.generations) == (4.0, 20.0, 5, 2, 20, 15)
    assert (m.rho, m.mu, m.lam, m.alpha, m.s_penalty, m.sigma) == (0.5, 1.0, 1.0, 1.0, 1e5, 1e5)
    for q in (t.q, r.q, r.r, t.compensation, r.compensation):
        assert q == (1.0, 1.0, 1.0)
    assert t.r == (1.0, 3.0, 3.0)  # documented deviation: tilt moves weigh 3
    assert t.du_scale is t.du_max is r.du_scale is r.du_max is None
    assert hierarchy_config("paper").translational.r == (1.0, 1.0, 1.0)  # the first release's MPC
    assert m.strategy == "adaptive" and m.warm_start
    assert PaperMPC(config).psi_r == pytest.approx(math.pi / 6)
    paper = hierarchy_config("paper")
    steps = (paper.rotational.horizon, paper.rotational.control_horizon)
    assert (paper.translational.hz, paper.rotational.hz, steps) == (4.0, 4.0, (3, 2))
    assert paper.de_config("rotational") == paper.de_config("translational")  # Table 3 budget for both loops
    assert paper.rotational == SubsystemSettings(hz=4.0)  # Table 3 throughout
    assert m.de_config() == m.de_config("translational") != m.de_config("rotational")


@pytest.mark.parametrize("bad", [{"translational.horizon": 0}, {"translational.control_horizon": 4},
                                 {"fallback": "panic"}, {"rho": -1.0}, {"max_tilt_rad": 2.0},
                                 {"translational.pop_size": 3}, {"rotational.pop_size": 5},
                                 {"rotational.du_scale": (1.0, 0.0, 1.0)}, {"tilt_lag": "sometimes"},
                                 {"inner_loop": "pd"}, {"rate_limits": "some"}, {"rotational.hz": 6.0},
                                 {"rotational.control_horizon": 9}, {"terminal_scale": -1.0},
                                 {"tilt_lag": "step_response", "inner_loop": "mpc"}])
def test_invalid_settings_raise(bad):
    with pytest.raises(ValueError):
        resolve_settings(MPCConfig(), None, bad)


@pytest.mark.parametrize("bad", [{"hz": 0.0}, {"hz": math.inf}, {"horizon": 0}, {"horizon": 2.5},
                                 {"control_horizon": 0}, {"control_horizon": 4}, {"pop_size": 0},
                                 {"generations": -1}, {"q": (1.0, -1.0, 1.0)}, {"q": (1.0, 1.0)},
                                 {"r": (1.0, math.nan, 1.0)}, {"du_scale": (1.0, 0.0, 1.0)},
                                 {"du_max": (1.0, 1.0, 0.0)}, {"compensation": (1.0, math.inf, 1.0)}])
def test_invalid_subsystem_settings_raise(bad):
    with pytest.raises(ValueError, match=f"SubsystemSettings.{next(iter(bad))} "):
        SubsystemSettings(**bad)
    with pytest.raises(ValueError, match=f"MPCConfig.rotational.{next(iter(bad))} "):  # named by where it is set
        resolve_settings(None, "fast", {f"rotational.{k}": v for k, v in bad.items()})


def test_subsystem_settings_values():
    """Move limits may be inf (that input unlimited); integral floats (JSON 3.0) become ints; an
    ``MPCConfig`` subsystem must be a ``SubsystemSettings``."""
    SubsystemSettings(du_max=(1.0, math.inf, 2.0))
    whole = SubsystemSettings(horizon=4.0, control_horizon=2.0, pop_size=20.0, generations=5.0)
    assert whole == SubsystemSettings(horizon=4, control_horizon=2, pop_size=20, generations=5)
    assert all(type(getattr(whole, f)) is int for f in ("horizon", "control_horizon", "pop_size", "generations"))
    with pytest.raises(ValueError, match="must be a SubsystemSettings"):
        MPCConfig(rotational={"hz": 20.0})


def test_unknown_override_and_wrong_action_mode_raise(config):
    with pytest.raises(ValueError, match="unknown MPC setting"):
        ConventionalMPC(config, horizn=3)
    with pytest.raises(ValueError, match="thrust_torque"):
        PaperMPC(make_config("paper", action_mode="translational").public())
    with pytest.raises(ValueError, match="translational"):
        ConventionalMPC(config)
    with pytest.raises(ValueError, match="control_hz=20"):
        FastMPC(config)
    assert ConventionalMPC.env_overrides() == {"action_mode": "translational", "control_hz": 4.0}
    assert PaperMPC.env_overrides() == {"action_mode": "thrust_torque", "control_hz": 4.0}
    assert PaperMPC.env_overrides(horizon=5)["preview_steps"] == 5
    # the fast hierarchy runs the env at 20 Hz and needs the preview of 3 translational periods
    assert FastMPC.env_overrides() == {"action_mode": "thrust_torque", "control_hz": 20.0,
                                               "preview_steps": 15}
    assert ConventionalMPC.env_overrides(hierarchy="fast", rotational_hz=8.0)["control_hz"] == 8.0
    assert ConventionalMPC.env_overrides(hierarchy="fast", **{"rotational.hz": 8.0})["control_hz"] == 8.0


def test_move_scale(config):
    trans, rot = move_scale(config, 0.6)
    p = config.params
    # a U1 move of trans[0] newtons moves z by 1 m over one period from rest; same for the angles
    assert trans[0] / p.mass_kg * T * T / 2 == pytest.approx(1.0)
    assert p.arm_m * rot[0] / p.ixx * T * T / 2 == pytest.approx(1.0)
    assert rot[2] / p.izz * T * T / 2 == pytest.approx(1.0)
    assert trans[1] == trans[2] == pytest.approx(math.sin(0.6))
    _, rot20 = move_scale(config, 0.6, 0.25, 0.05)  # the rotational MPC's own period
    assert p.arm_m * rot20[0] / p.ixx * 0.05 ** 2 / 2 == pytest.approx(1.0)


@pytest.mark.parametrize("tilt_lag", ["step_response", "trapezoid", "delay", "none"])
def test_lqr_terminal_is_the_cost_to_go_of_the_mpc_model(config, tilt_lag):
    """Per axis, [e, e_v] P [e, e_v] is the cost the best input sequence pays from that error on, with
    the MPC's stage cost (q e^2 + q_v e_v^2 + rho r (a(k) - a(k-1))^2) and the period acceleration the
    tilt lag makes of the inputs; checked by rolling the closed loop out. Scale 0: no terminal cost."""
    m = MPCConfig(tilt_lag=tilt_lag)
    scale, _ = move_scale(config, m.max_tilt_rad)
    p3 = lqr_terminal(config, m, scale, T)
    assert np.all(lqr_terminal(config, MPCConfig(terminal_scale=0.0), scale, T) == 0)
    c1 = tilt_lag_weight(config, m, T)
    lag = (1.0 - c1, c1)
    for axis, acc, r_move, (c0, c1) in ((0, 9.81 * scale[1], m.translational.r[1], lag),
                                        (2, scale[0] / config.params.mass_kg, m.translational.r[0], (0.0, 1.0))):
        pm = np.array([[p3[axis, 0], p3[axis, 1]], [p3[axis, 1], p3[axis, 2]]]) / m.terminal_scale
        assert np.all(np.linalg.eigvalsh(pm) > 0)
        q, qv, r = 1.0, m.q_velocity[axis], m.rho * r_move / acc ** 2
        # the best input sequence from [e, e_v] = (1, -0.5), no pending acceleration: least squares in
        # the accelerations a(0..n-1) of the cost of states 0..n (state 0's own term included, as in LQR)
        n, e0 = 120, np.array([1.0, -0.5])
        eye = np.eye(n)
        lin, free_x = np.zeros((2, n)), e0.copy()  # state = free_x + lin @ a
        rows, rhs = [], []
        for k in range(n):
            a_now, a_prev = eye[k], (eye[k - 1] if k else np.zeros(n))
            acc_k = c0 * a_prev + c1 * a_now
            lin = np.vstack([lin[0] + T * lin[1] + T * T / 2 * acc_k, lin[1] + T * acc_k])
            free_x = np.array([free_x[0] + T * free_x[1], free_x[1]])
            rows += [np.sqrt(q) * lin[0], np.sqrt(qv) * lin[1], np.sqrt(r) * (a_now - a_prev)]
            rhs += [-np.sqrt(q) * free_x[0], -np.sqrt(qv) * free_x[1], 0.0]
        rows, rhs = np.array(rows), np.array(rhs)
        sol, *_ = np.linalg.lstsq(rows, rhs, rcond=None)
        best = q * e0[0] ** 2 + qv * e0[1] ** 2 + float(np.sum((rows @ sol - rhs) ** 2))
        np.testing.assert_allclose(e0 @ pm @ e0, best, rtol=1e-6)


def test_step_response_tilt_lag_is_the_built_in_loops_period_mean(config):
    """The "step_response" weight is the mean tilt the env's own attitude loop reaches over one period
    after a small tilt step from hover (flown substep by substep, trapezoid rule), per unit step; the
    default resolves to it over the built-in loop, to "trapezoid" over a rotational MPC."""
    from quad_formation_env import dynamics
    from quad_formation_env.attitude import closed_loop_quad_nb
    from quad_formation_env.params import pack

    assert MPCConfig().tilt_lag_mode == "step_response"
    assert hierarchy_config("fast").tilt_lag_mode == "trapezoid"
    assert hierarchy_config("paper").tilt_lag_mode == "delay"
    c1 = tilt_lag_weight(config, MPCConfig(), T)
    assert 0.25 < c1 < 0.4  # wn 10 rad/s, critically damped, over 0.25 s
    p, lim = pack(config.params), config.limits
    gains, n_sub = config.attitude_gains.vector(), int(round(config.physics_hz * T))
    x, out, u_mean = np.zeros(12), np.zeros(12), np.zeros(4)
    step = np.array([config.params.hover_thrust_n, 0.02, -0.01])
    tilts = [np.zeros(2)]
    for _ in range(n_sub):
        closed_loop_quad_nb(x, step, 0.0, gains, p, p, lim.u_low.astype(float), lim.u_high.astype(float),
                            np.zeros((1, 3)), np.zeros((0, 6)), T / n_sub, 1, out, u_mean)
        x = out.copy()
        tilts.append(dynamics.thrust_direction(x[None, [6, 8, 10]])[0, :2])
    tilts = np.array(tilts)
    mean = (tilts[1:-1].sum(axis=0) + 0.5 * (tilts[0] + tilts[-1])) / n_sub
    np.testing.assert_allclose(mean, c1 * step[1:], rtol=0.02)


# ---------------------------------------------------------------- compiled cost vs reference


def reference_cost(kind, cand, pred, u_prev, ref, comp, nb_pos, coll, comm, m: MPCConfig, xlim, ulim, dulim,
                   tilt_sin, du_scale, q, q_rate, d_safe, d_com, terminal=None):
    """Eqs. (11a)/(12a) + (13)-(16), written plainly. Returns (cost, penalty)."""
    hp, hu = m.translational.horizon, m.translational.control_horizon
    u = cand.reshape(hu, 3)
    y = pred[:, 0::2] + comp
    err = y - ref[:, 0::2]
    if kind == 1:
        err[:, 2] = (err[:, 2] + np.pi) % (2 * np.pi) - np.pi
    track = np.sum(q * err ** 2) + np.sum(q_rate * (pred[:, 1::2] - ref[:, 1::2]) ** 2)
    ev = pred[-1, 1::2] - ref[-1, 1::2]
    terminal = np.zeros((3, 3)) if terminal is None else terminal
    for a in range(3):
        pm = np.array([[terminal[a, 0], terminal[a, 1]], [terminal[a, 1], terminal[a, 2]]])
        e = np.array([err[-1, a], ev[a]])
        track += e @ pm @ e
    du = np.diff(np.vstack([u_prev, u]), axis=0)
    move = m.rho * np.sum((du / du_scale) ** 2)

    def viol(v, lo, hi):
        return np.sum(np.where(v < lo, lo - v, 0.0) ** 2 + np.where(v > hi, v - hi, 0.0) ** 2)

    states = pred.copy()
    states[:, 0::2] = y
    pen_x = sum(viol(states[j], xlim[0], xlim[1]) for j in range(hp))
    pen_u = sum(viol(u[j], ulim[0], ulim[1]) for j in range(hu))
    if kind == 0:
        pen_u += sum(max(np.hypot(u[j, 1], u[j, 2]) - tilt_sin, 0.0) ** 2 for j in range(hu))
    pen_du = sum(viol(du[j], dulim[0], dulim[1]) for j in range(hu))
    d = np.linalg.norm(y[None] - nb_pos, axis=-1)  # (M, H_p)
    lterm = np.sum((coll[:, None] * np.maximum(0, d_safe - d) + comm[:, None] * np.maximum(0, d - d_com)) ** 2)
    s = m.s_penalty
    penalty = s * (m.mu * pen_x + m.alpha * pen_du) + m.sigma * lterm
    return track + move + s * m.lam * pen_u + penalty, penalty


@pytest.mark.parametrize("kind", [0, 1])
def test_compiled_cost_matches_reference(config, kind):
    rng = np.random.default_rng(kind)
    m = MPCConfig(translational=SubsystemSettings(du_max=(5.0, 0.1, 0.1)),
                  rotational=SubsystemSettings(du_max=(10.0, 10.0, 2.0)))
    n_prob, n_pop, hp, hu, n_nb = 3, 8, m.translational.horizon, m.translational.control_horizon, 4 if kind == 0 else 0
    if kind == 0:
        lo, hi = np.array([0.0, -0.7, -0.7]), np.array([60.0, 0.7, 0.7])
        xlim = np.stack([np.full(6, -np.inf), np.full(6, np.inf)])
        tilt_sin = math.sin(0.6)
    else:
        lo, hi = np.array([-50.0, -50.0, -10.0]), np.array([50.0, 50.0, 10.0])
        xlim = np.stack([-np.array([0.3, 1, 0.3, 1, np.pi, 1]), np.array([0.3, 1, 0.3, 1, np.pi, 1])])
        tilt_sin = 2.0
    pop = rng.uniform(np.tile(lo, hu) * 1.2, np.tile(hi, hu) * 1.2, (n_prob, n_pop, 3 * hu))
    x0 = rng.normal(0, 0.5, (n_prob, 6))
    lag = np.zeros((n_prob, 3))
    u_prev = rng.uniform(lo, hi, (n_prob, 3))
    ref = rng.normal(0, 0.5, (n_prob, hp, 6))
    comp = rng.normal(0, 0.05, (n_prob, 3))
    nb_pos = x0[:, None, None, 0::2] + rng.normal(0, 1.0, (n_prob, n_nb, hp, 3))
    nb_pos[:, :1] = x0[:, None, None, 0::2] + rng.normal(0, 60.0, (n_prob, 1, hp, 3))  # far: comm term
    coll = (rng.uniform(size=(n_prob, n_nb)) < 0.8).astype(float)
    comm = np.ones((n_prob, n_nb))
    ulim = np.stack([lo, hi])
    du_max = np.asarray(m.translational.du_max if kind == 0 else m.rotational.du_max)
    dulim = np.stack([-du_max, du_max])
    du_scale = np.array([7.0, 0.5, 0.5]) if kind == 0 else np.array([40.0, 40.0, 8.0])
    q, q_rate = np.array([1.0, 2.0, 0.5]), np.array([0.1, 0.2, 0.3])
    terminal = rng.uniform(0.1, 2.0, (3, 3))
    w = settings_vector(hp, hu, q, (1, 1, 1), du_scale, q_rate, m.rho, m.mu, m.lam, m.alpha, m.s_penalty,
                        m.sigma if kind == 0 else 0.0, config.d_safe_m, config.d_com_m, tilt_sin, kind == 1,
                        kind == 1, True, 1.0, terminal=terminal)
    pred_model = NominalPredictor(config)
    costs = {}
    for fused in (True, False):
        sc = SubsystemCost(("translational", "rotational")[kind], pred_model, x0, lag, u_prev, ref, comp, nb_pos,
                           coll, comm, w, xlim, ulim, dulim, np.arange(n_prob), fused)
        assert sc.fused == fused
        costs[fused] = (sc(pop), sc.last_penalty.copy())
    np.testing.assert_allclose(costs[True][0], costs[False][0], rtol=1e-12)
    sub = ("translational", "rotational")[kind]
    for p in range(n_prob):
        for i in range(n_pop):
            cand = pop[p, i]
            u_seq = cand.reshape(hu, 3)[np.minimum(np.arange(hp), hu - 1)]
            if kind == 0:  # the model sees the tilt projected onto the disc
                norm = np.linalg.norm(u_seq[:, 1:], axis=1, keepdims=True)
                u_seq[:, 1:] *= np.minimum(1.0, tilt_sin / norm)
            pred = pred_model.predict(sub, x0[p:p + 1], u_seq[None])[0]
            c, pen = reference_cost(kind, cand, pred, u_prev[p], ref[p], comp[p], nb_pos[p], coll[p], comm[p], m,
                                    xlim, ulim, dulim, tilt_sin, du_scale, q, q_rate, config.d_safe_m,
                                    config.d_com_m, terminal)
            assert costs[True][0][p, i] == pytest.approx(c, rel=1e-9)
            assert costs[True][1][p, i] == pytest.approx(pen, rel=1e-9, abs=1e-9)


@pytest.mark.parametrize("mode, expected", [
    ("none", [[20.0, 0.1, 0.2], [25.0, 0.3, 0.4], [25.0, 0.3, 0.4]]),
    ("delay", [[20.0, -0.05, 0.07], [25.0, 0.1, 0.2], [25.0, 0.3, 0.4]]),
    ("trapezoid", [[20.0, 0.025, 0.135], [25.0, 0.2, 0.3], [25.0, 0.3, 0.4]]),
    ("step_response", None),
])
def test_tilt_lag_input_timing(config, mode, expected):
    """Period j's input: none = u(k+j); delay = the tilt at the period's start (measured for j = 0);
    trapezoid = the mean of the tilts at start and end; in general (1 - c1) start + c1 u(k+j), the
    blend the LQR terminal cost assumes. U1 is never delayed; inputs held after H_u."""
    from agents.mpc.cost import decode

    c1 = tilt_lag_weight(config, MPCConfig(tilt_lag=mode), T)
    w = settings_vector(3, 2, (1, 1, 1), (1, 1, 1), (1, 1, 1), (0, 0, 0), 0.5, 1, 1, 1, 1e5, 1e5, 1, 50, 2.0, False,
                        False, False, c1)
    pop = np.array([[[20.0, 0.1, 0.2, 25.0, 0.3, 0.4]]])
    out = np.empty((1, 3, 3))
    decode(0, pop, np.array([[0.0, -0.05, 0.07]]), w, out)
    if expected is not None:
        np.testing.assert_allclose(out[0], expected)
    c0 = 1.0 - c1
    tilts = np.array([[-0.05, 0.07], [0.1, 0.2], [0.3, 0.4], [0.3, 0.4]])  # the measured one, then u(k), u(k+1)...
    np.testing.assert_allclose(out[0, :, 1:], c0 * tilts[:3] + c1 * tilts[1:])
    decode(1, pop, np.array([[0.0, -0.05, 0.07]]), w, out)  # no lag in the rotational subsystem
    np.testing.assert_allclose(out[0], [[20.0, 0.1, 0.2], [25.0, 0.3, 0.4], [25.0, 0.3, 0.4]])


# ---------------------------------------------------------------- the policy


def _observations(config, seed=0, cls=PaperMPC):
    import quad_formation_env as qfe

    env = qfe.parallel_env(scenario="paper", **cls.env_overrides())
    obs, _ = env.reset(seed=seed)
    return env, obs


SMALL = {"pop_size": 12, "generations": 6}


def test_act_contract(config):
    env, obs = _observations(config)
    pol = PaperMPC(env.public_config, **SMALL)
    pol.reset(seed=3)
    act = pol.act(obs)
    space = env.action_space("quad_0")
    assert set(act) == set(obs)
    for a in act.values():
        assert a.dtype == np.float32 and a.shape == (4,) and np.all(np.isfinite(a)) and space.contains(a)
    pol.reset(seed=3)
    again = pol.act(obs)
    for k in act:
        np.testing.assert_array_equal(act[k], again[k])
    assert "compute_ms" in pol.diagnostics and set(pol.diagnostics["best_cost"]) == {"translational", "rotational"}
    # a subset of agents (others done) is fine
    part = pol.act({"quad_0": obs["quad_0"], "quad_3": obs["quad_3"]})
    assert set(part) == {"quad_0", "quad_3"}


def test_nan_observation_raises(config):
    env, obs = _observations(config)
    pol = PaperMPC(env.public_config, **SMALL)
    obs["quad_1"] = obs["quad_1"].copy()
    obs["quad_1"][4] = np.nan
    with pytest.raises(ValueError, match="quad_1"):
        pol.act(obs)
    with pytest.raises(KeyError):
        pol.act({"quad_9": obs["quad_0"]})
    with pytest.raises(ValueError, match="entries"):
        pol.act({"quad_0": obs["quad_0"][:-1]})


def test_one_batched_de_call_per_subsystem_and_warm_start(config, monkeypatch):
    env, obs = _observations(config)
    pol = PaperMPC(env.public_config, **SMALL)
    calls = []
    real = de.minimize

    def spy(cost, low, high, rng, cfg, init=None, n_problems=None):
        calls.append((np.shape(low), None if init is None else init.copy()))
        return real(cost, low, high, rng, cfg, init=init, n_problems=n_problems)

    monkeypatch.setattr(mpc_mod.de, "minimize", spy)
    pol.act(obs)
    assert [c[0] for c in calls] == [(5, 6), (5, 6)]
    plan_z = pol.warm_rows["translational"].copy()  # translational plans (eq. 35 warm start)
    calls.clear()
    pol.act(obs)
    init = calls[0][1]
    np.testing.assert_allclose(init[:, 0], np.concatenate([plan_z[:, 3:], plan_z[:, 3:]], 1))  # eq. (35)
    np.testing.assert_allclose(init[:, 1], np.tile(plan_z[:, :3], (1, 2)))  # hold the applied input


def test_infeasible_step_falls_back_and_flags(config):
    env, obs = _observations(config)
    lay = ObservationLayout(config.n_quads, config.preview_steps)
    obs = {k: v.copy() for k, v in obs.items()}
    state = lay.slices["state"]
    obs["quad_2"][state.start + 7] = 9.0  # phidot far beyond what 50 N m can undo in one period
    for fallback in ("hover", "previous", "best"):
        pol = PaperMPC(env.public_config, fallback=fallback, **SMALL)
        act = pol.act(obs)
        assert pol.diagnostics["infeasible"] == {"quad_2": ["rotational"]}
        assert pol.diagnostics["n_infeasible"]["rotational"] == 1
        assert np.all(np.isfinite(act["quad_2"])) and env.action_space("quad_2").contains(act["quad_2"])
        if fallback == "previous":
            np.testing.assert_array_equal(act["quad_2"][1:], 0.0)  # previous torques: none yet
        if fallback == "hover":
            assert act["quad_2"][1] < 0  # the PD law opposes the roll rate


class _PlainPredictor:
    """The nominal model behind the plain protocol only (no compiled fast path), as an RNN would be."""

    name = "plain"

    def __init__(self, config):
        self.inner = NominalPredictor(config)
        self.calls = []

    def predict(self, subsystem, x0, u_seq, agents=None):
        self.calls.append((subsystem, x0.shape, None if agents is None else np.asarray(agents).copy()))
        return self.inner.predict(subsystem, x0, u_seq, agents)

    def reset(self):
        self.calls.clear()

    def observe(self, subsystem, x_prev, u_prev, x_now, agents):
        self.calls.append(("observe", subsystem, len(agents)))

    def update(self):
        pass


def test_compiled_generation_loop_matches_the_python_loop(config):
    """The fused cost's ``evolve`` hook runs ``de.minimize``'s loop in compiled code: same result
    bit for bit as the Python loop around ``__call__``, for both subsystems, cold and warm."""
    env, obs = _observations(config)
    pol = PaperMPC(env.public_config, **SMALL)
    pol.act(obs)
    pol.act(obs)  # warm starts in place
    for sub, (cost, low, high, init) in pol.last_problem.items():
        assert cost.evolve is not None, sub
        for seeds in (None, init):
            cfg = de.DEConfig(pop_size=SMALL["pop_size"], generations=12, tol=1e-9 if seeds is None else None)
            fast = de.minimize(cost, low, high, np.random.default_rng(3), cfg, init=seeds)
            slow = de.minimize(lambda x, c=cost: c(x), low, high, np.random.default_rng(3), cfg, init=seeds)
            assert fast.generations == slow.generations
            for field in ("x", "cost", "population", "costs", "history"):
                np.testing.assert_array_equal(getattr(fast, field), getattr(slow, field), err_msg=f"{sub} {field}")


def test_plugged_predictor_gives_same_actions(config):
    """A predictor without the fused path goes through ``predict`` once per generation on the whole
    batch and yields the same actions as the fused nominal path."""
    env, obs = _observations(config)
    plain = _PlainPredictor(env.public_config)
    rnn = PaperMPC(env.public_config, predictor=plain, **SMALL)
    ref = PaperMPC(env.public_config, **SMALL)
    for pol in (rnn, ref):
        pol.reset(seed=5)
    a, b = rnn.act(obs), ref.act(obs)
    for k in a:
        np.testing.assert_allclose(a[k], b[k], rtol=1e-6)
    batch = [c for c in plain.calls if c[0] == "translational" and c[1][0] == 5 * SMALL["pop_size"]]
    assert len(batch) == SMALL["generations"] + 1
    np.testing.assert_array_equal(batch[0][2], np.repeat(np.arange(5), SMALL["pop_size"]))
    rnn.act(obs)
    assert ("observe", "rotational", 5) in plain.calls

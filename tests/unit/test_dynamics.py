"""Physics: equilibria, free fall, RK4 order, batching, and the compiled kernel against plain numpy."""

from __future__ import annotations

import numpy as np
import pytest

from quad_formation_env import dynamics
from quad_formation_env.params import PlantEffects, QuadParams, pack
from quad_formation_env.state import PHI, PSI, THETA, U1, XDOT, ZDOT, Z, pack_state

P = QuadParams()


def reference_derivative(s: np.ndarray, u: np.ndarray, p: QuadParams, e: PlantEffects, wind: np.ndarray) -> np.ndarray:
    """Plain-numpy twin of the full model (DESIGN section 4 + PlantEffects), one quad."""
    m = p.mass_kg * e.mass_scale
    ixx, iyy, izz = (i * e.inertia_scale for i in (p.ixx, p.iyy, p.izz))
    x, xd, y, yd, z, zd, phi, phid, th, thd, psi, psid = s
    u1, u2, u3, u4 = u
    kt, kr = np.array(e.translational_drag_nspm), np.array(e.rotational_drag_nmsprad)
    ux = np.cos(phi) * np.sin(th) * np.cos(psi) + np.sin(phi) * np.sin(psi)
    uy = np.cos(phi) * np.sin(th) * np.sin(psi) - np.sin(phi) * np.cos(psi)
    uz = np.cos(phi) * np.cos(th)
    # rotor speeds from U1..U4 (b, d) for the gyroscopic term
    b, d = p.thrust_factor, p.drag_factor
    a = np.array([[b, b, b, b], [0, -b, 0, b], [-b, 0, b, 0], [-d, d, -d, d]])
    w2 = np.maximum(np.linalg.solve(a, u), 0.0)
    om = np.sqrt(w2)
    omega_r = om[1] + om[3] - om[0] - om[2]
    jr = e.rotor_inertia_kgm2
    return np.array([
        xd, (ux * u1 - kt[0] * (xd - wind[0])) / m,
        yd, (uy * u1 - kt[1] * (yd - wind[1])) / m,
        zd, (uz * u1 - kt[2] * (zd - wind[2])) / m - p.gravity_mps2,
        phid, (thd * psid * (iyy - izz) + p.arm_m * u2 - kr[0] * phid - jr * omega_r * thd) / ixx,
        thd, (phid * psid * (izz - ixx) + p.arm_m * u3 - kr[1] * thd + jr * omega_r * phid) / iyy,
        psid, (phid * thd * (ixx - iyy) + u4 - kr[2] * psid) / izz,
    ])


def reference_rk4(s, u, p, e, wind, h):
    f = lambda x: reference_derivative(x, u, p, e, wind)  # noqa: E731
    k1 = f(s)
    k2 = f(s + 0.5 * h * k1)
    k3 = f(s + 0.5 * h * k2)
    k4 = f(s + h * k3)
    return s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def random_states(rng, n):
    s = rng.normal(0, 1, (n, 12))
    s[:, [PHI, THETA]] = rng.uniform(-0.6, 0.6, (n, 2))
    s[:, PSI] = rng.uniform(-3, 3, n)
    return s


def random_inputs(rng, n):
    return np.column_stack([rng.uniform(10, 50, n), rng.uniform(-5, 5, (n, 2)), rng.uniform(-1, 1, n)])


@pytest.mark.parametrize("effects", [PlantEffects(), PlantEffects.paper()], ids=["nominal", "paper_effects"])
def test_compiled_derivative_matches_numpy_reference(rng, effects):
    s, u = random_states(rng, 20), random_inputs(rng, 20)
    wind = np.array([1.0, -0.5, 0.3])
    got = dynamics.derivative(s, u, P, effects, wind_mps=wind)
    want = np.stack([reference_derivative(s[i], u[i], P, effects, wind) for i in range(20)])
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("per_substep_wind", [False, True], ids=["held_wind", "wind_per_substep"])
def test_compiled_zoh_step_matches_numpy_reference(rng, per_substep_wind):
    effects = PlantEffects.paper()
    s, u = random_states(rng, 6), random_inputs(rng, 6)
    wind = rng.normal(0, 1, (6, 5, 3)) if per_substep_wind else np.array([0.5, 0.2, 0.0])
    noise = rng.normal(0, 0.01, (6, 5, 6))
    got = dynamics.step(s, u, P, 0.25, 5, effects, wind_mps=wind, noise=noise)
    for i in range(6):
        x = s[i].copy()
        for k in range(5):
            x = reference_rk4(x, u[i], P, effects, wind[i, k] if per_substep_wind else wind, 0.05)
            x[[1, 3, 5, 7, 9, 11]] += noise[i, k]
        np.testing.assert_allclose(got[i], x, rtol=1e-11, atol=1e-11)


def test_hover_equilibrium_has_no_drift():
    s0 = pack_state([1.0, 2.0, 3.0])
    u = np.array([P.hover_thrust_n, 0.0, 0.0, 0.0])
    s = s0
    for _ in range(200):  # 50 s at 4 Hz, 25 substeps each
        s = dynamics.step(s, u, P, 0.25, 25)
    np.testing.assert_allclose(s, s0, atol=1e-9)


def test_free_fall_is_exact_parabola():
    z0, t = 100.0, 2.0
    s = dynamics.step(pack_state([0.0, 0.0, z0]), np.zeros(4), P, t, 40)
    assert s[Z] == pytest.approx(z0 - 0.5 * P.gravity_mps2 * t**2, abs=1e-9)
    assert s[ZDOT] == pytest.approx(-P.gravity_mps2 * t, abs=1e-9)
    assert np.all(s[[0, 2, XDOT, 6, 7, 8, 9, 10, 11]] == 0.0)


def test_rk4_is_fourth_order():
    s0 = pack_state([0, 0, 0], [1.0, -0.5, 0.2], [0.3, -0.2, 0.5], [0.4, 0.3, -0.6])
    u = np.array([25.0, 2.0, -1.5, 0.8])
    p = pack(P, PlantEffects.paper())
    exact = dynamics.step(s0, u, p, 1.0, 4096)
    errors = [np.max(np.abs(dynamics.step(s0, u, p, 1.0, n) - exact)) for n in (8, 16, 32, 64)]
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    assert np.all(ratios > 13) and np.all(ratios < 19), ratios


def test_batched_equals_looped(rng):
    s, u = random_states(rng, 24).reshape(2, 3, 4, 12), random_inputs(rng, 24).reshape(2, 3, 4, 4)
    noise = rng.normal(0, 0.01, (2, 3, 4, 10, 6))
    p = pack(P, PlantEffects.paper())
    batched = dynamics.step(s, u, p, 0.25, 10, noise=noise)
    for idx in np.ndindex(2, 3, 4):
        single = dynamics.step(s[idx], u[idx], p, 0.25, 10, noise=noise[idx])
        assert np.array_equal(batched[idx], single)


def test_translational_subsystem_matches_full_model(rng):
    s = random_states(rng, 10)
    u1 = rng.uniform(10, 40, 10)
    phi, th, psi = s[:, PHI], s[:, THETA], s[:, PSI]
    ux = np.cos(phi) * np.sin(th) * np.cos(psi) + np.sin(phi) * np.sin(psi)
    uy = np.cos(phi) * np.sin(th) * np.sin(psi) - np.sin(phi) * np.cos(psi)
    full = dynamics.derivative(s, np.column_stack([u1, np.zeros((10, 3))]), P)
    sub = dynamics.translational_derivative(s[:, :6], np.column_stack([u1, ux, uy]), P)
    np.testing.assert_allclose(sub, full[:, :6], atol=1e-12)


def test_hover_input_sits_mid_range():
    assert 0 < P.hover_thrust_n < 60
    hover = np.array([P.hover_thrust_n, 0, 0, 0])
    assert dynamics.derivative(pack_state([0, 0, 0]), hover, P)[ZDOT] == pytest.approx(0)
    assert U1 == 0

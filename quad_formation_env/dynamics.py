"""THE physics: quadrotor equations of motion, RK4, zero-order-hold rollouts.

This is the only place the equations of motion live (see the Design notes, docs/design.md). The env,
the vector env, the nominal MPC predictor and the data generator call it; they
differ only in the parameters they pass (``params.pack(params, effects)``) and
in the number of leading batch dimensions.

Model (earth frame, z up, Z-Y-X Euler angles), with the plant effects of
``PlantEffects`` (zero for the nominal model)::

    xddot = (u_x U1 - k_tx (xdot - w_x)) / m,  u_x = cphi stheta cpsi + sphi spsi
    yddot = (u_y U1 - k_ty (ydot - w_y)) / m,  u_y = cphi stheta spsi - sphi cpsi
    zddot = (u_z U1 - k_tz (zdot - w_z)) / m - g,  u_z = cphi ctheta
    phiddot   = (thetadot psidot (Iyy - Izz) + l U2 - k_rx phidot - J_r Om_r thetadot) / Ixx
    thetaddot = (phidot psidot (Izz - Ixx) + l U3 - k_ry thetadot + J_r Om_r phidot) / Iyy
    psiddot   = (phidot thetadot (Ixx - Iyy) + U4 - k_rz psidot) / Izz

The translational subsystem with inputs ``u^zeta = [U1, u_x, u_y]`` uses the
identity ``u_z = cphi ctheta = sqrt(1 - u_x^2 - u_y^2)`` (from eq. 1, valid for
tilt below pi/2), so it is a closed 6-state system as the MPC needs.

Shapes: ``state (..., 12)``, ``u (..., 4)``, ``wind_mps (..., 3)``; subsystem
states ``(..., 6)`` and inputs ``(..., 3)``. All float64. The ``*_nb`` functions
are compiled single-quad building blocks for other compiled kernels (attitude
loop, MPC cost); the public functions are batched numpy front ends.
"""

from __future__ import annotations

import enum
import math

import numpy as np
from numba import njit

from .jit import JIT, LEAF, inner
from .params import P_ARM, P_B, P_D, P_G, P_IXX, P_IYY, P_IZZ, P_JR, P_MASS, PlantEffects, QuadParams, pack
from .state import INPUT_DIM, PHI, PSI, STATE_DIM, THETA

TRANSLATIONAL_KIND = 0
ROTATIONAL_KIND = 1


class Subsystem(str, enum.Enum):
    """The translational (x^zeta, ``[U1, u_x, u_y]``) and rotational (x^eta, ``[U2, U3, U4]``)
    subsystems. ``str``-valued: a member equals, hashes, prints and serializes (JSON, CLI
    choices, dict keys) as its plain name; ``kind`` is the int code compiled kernels take."""

    TRANSLATIONAL = "translational"
    ROTATIONAL = "rotational"

    __str__ = str.__str__
    __format__ = str.__format__
    __repr__ = str.__repr__

    @property
    def kind(self) -> int:
        """``TRANSLATIONAL_KIND`` or ``ROTATIONAL_KIND``."""
        return TRANSLATIONAL_KIND if self is Subsystem.TRANSLATIONAL else ROTATIONAL_KIND


SUBSYSTEMS = tuple(Subsystem)
"""Both subsystems, translational first."""


# ---------------------------------------------------------------- eq. (1): attitude <-> intermediate inputs


def thrust_direction(attitude_rad: np.ndarray) -> np.ndarray:
    """Eq. (1): ``(u_x, u_y, u_z) (..., 3)``, the unit thrust direction, for Euler angles
    ``(phi, theta, psi) (..., 3)`` [rad] (numpy; ``thrust_direction_nb`` is its compiled twin)."""
    att = np.asarray(attitude_rad, dtype=np.float64)
    cphi, sphi = np.cos(att[..., 0]), np.sin(att[..., 0])
    cth, sth = np.cos(att[..., 1]), np.sin(att[..., 1])
    cpsi, spsi = np.cos(att[..., 2]), np.sin(att[..., 2])
    return np.stack([cphi * sth * cpsi + sphi * spsi, cphi * sth * spsi - sphi * cpsi, cphi * cth], axis=-1)


@njit(**JIT)
def thrust_direction_nb(phi, theta, psi):
    """Compiled twin of ``thrust_direction`` for one quad: ``(u_x, u_y, u_z)`` from scalar angles."""
    cphi, sphi = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(theta), math.sin(theta)
    cpsi, spsi = math.cos(psi), math.sin(psi)
    return cphi * sth * cpsi + sphi * spsi, cphi * sth * spsi - sphi * cpsi, cphi * cth


def vertical_input(ux, uy):
    """``u_z = cphi ctheta = sqrt(1 - u_x^2 - u_y^2)`` (eq. 1, tilt below pi/2) of scalars or arrays
    (numpy; ``vertical_input_nb`` is its compiled twin, the same bits)."""
    ux, uy = np.asarray(ux, dtype=np.float64), np.asarray(uy, dtype=np.float64)
    return np.sqrt(np.maximum(1.0 - ux * ux - uy * uy, 0.0))[()]


@inner
def vertical_input_nb(ux, uy):
    """Compiled twin of ``vertical_input`` for scalars."""
    return np.sqrt(np.maximum(1.0 - ux * ux - uy * uy, 0.0))


@inner
def tilt_from_translational_nb(ux, uy, psi_r):
    """Eq. (1) inverted for scalars: ``(phi_r, theta_r)`` [rad] for intermediate inputs and yaw.

    ``sphi = u_x spsi - u_y cpsi``, ``cphi stheta = u_x cpsi + u_y spsi``, ``cphi ctheta = u_z``."""
    sphi = np.minimum(np.maximum(ux * np.sin(psi_r) - uy * np.cos(psi_r), -1.0), 1.0)
    cphi_sth = ux * np.cos(psi_r) + uy * np.sin(psi_r)
    return np.arcsin(sphi), np.arctan2(cphi_sth, vertical_input_nb(ux, uy))


@njit(**LEAF)
def _tilt_kernel(ux, uy, psi_r, phi, theta):
    for b in range(ux.shape[0]):
        phi[b], theta[b] = tilt_from_translational_nb(ux[b], uy[b], psi_r[b])


def tilt_specs() -> list[tuple]:
    """``[(dispatcher, args)]`` of ``tilt_from_translational``'s kernel (``quad_formation_env.warmup``)."""
    a = np.zeros(1)
    return [(_tilt_kernel, (a, a, a, a, a))]


def tilt_from_translational(ux, uy, psi_r):
    """Eq. (1) inverted: ``(phi_r, theta_r)`` [rad] for intermediate inputs and yaw, scalars or arrays
    (broadcast); one compiled loop over ``tilt_from_translational_nb`` (float64)."""
    shape = np.broadcast_shapes(np.shape(ux), np.shape(uy), np.shape(psi_r))
    flat = [writable(v, shape).reshape(-1) for v in (ux, uy, psi_r)]
    phi, theta = np.empty(flat[0].shape), np.empty(flat[0].shape)
    _tilt_kernel(*flat, phi, theta)
    return phi.reshape(shape)[()], theta.reshape(shape)[()]


def translational_inputs(thrust_vector_n: np.ndarray) -> np.ndarray:
    """``[U1, u_x, u_y] (..., 3)`` for a thrust vector ``f (..., 3)`` [N] (earth frame):
    ``U1 = |f|``, ``(u_x, u_y) = (f_x, f_y) / |f|`` (eq. 1 read backwards)."""
    f = np.asarray(thrust_vector_n, dtype=np.float64)
    u1 = np.sqrt((f[..., 0] ** 2 + f[..., 1] ** 2) + f[..., 2] ** 2)
    return np.stack([u1, f[..., 0] / u1, f[..., 1] / u1], axis=-1)


# ---------------------------------------------------------------- compiled core


@inner
def rotor_speed_sum_nb(u1, u2, u3, u4, p):
    """Signed rotor speed sum Omega_r = Omega2 + Omega4 - Omega1 - Omega3 [rad/s] from inputs."""
    s = u1 / p[P_B]
    e = u4 / p[P_D]
    w24 = 0.5 * (s + e)
    w13 = 0.5 * (s - e)
    # max(a, 0.0) written out as numba's max computes it (``0.0 if 0.0 > a else a``, NaN kept): the same bits
    # without compiling numba's max as a function of its own (a cold start compiles every such helper)
    a4, a2 = 0.5 * (w24 + u2 / p[P_B]), 0.5 * (w24 - u2 / p[P_B])
    a3, a1 = 0.5 * (w13 + u3 / p[P_B]), 0.5 * (w13 - u3 / p[P_B])
    o4 = math.sqrt(0.0 if 0.0 > a4 else a4)
    o2 = math.sqrt(0.0 if 0.0 > a2 else a2)
    o3 = math.sqrt(0.0 if 0.0 > a3 else a3)
    o1 = math.sqrt(0.0 if 0.0 > a1 else a1)
    return o2 + o4 - o1 - o3


@njit(inline="always", **JIT)
def translational_accel_nb(xd, yd, zd, u1, ux, uy, uz, p, wx, wy, wz):
    """(xddot, yddot, zddot) [m/s^2] for velocities, thrust U1, eq. (1) inputs and wind [m/s]."""
    m = p[P_MASS]
    return ((ux * u1 - p[8] * (xd - wx)) / m, (uy * u1 - p[9] * (yd - wy)) / m,
            (uz * u1 - p[10] * (zd - wz)) / m - p[P_G])


@njit(inline="always", **JIT)
def rotational_accel_nb(phid, thetad, psid, u2, u3, u4, omega_r, p):
    """(phiddot, thetaddot, psiddot) [rad/s^2] for Euler rates, torques and rotor speed sum."""
    ixx, iyy, izz, jr = p[P_IXX], p[P_IYY], p[P_IZZ], p[P_JR]
    return ((thetad * psid * (iyy - izz) + p[P_ARM] * u2 - p[11] * phid - jr * omega_r * thetad) / ixx,
            (phid * psid * (izz - ixx) + p[P_ARM] * u3 - p[12] * thetad + jr * omega_r * phid) / iyy,
            (phid * thetad * (ixx - iyy) + u4 - p[13] * psid) / izz)


@inner
def translational_deriv_nb(xs, xo, u1, ux, uy, uz, p, wind, out, oo):
    """d/dt x^zeta for one quad: reads xs[xo:xo+6], writes out[oo:oo+6]; wind (3,)."""
    ax, ay, az = translational_accel_nb(xs[xo + 1], xs[xo + 3], xs[xo + 5], u1, ux, uy, uz, p,
                                        wind[0], wind[1], wind[2])
    out[oo], out[oo + 1], out[oo + 2] = xs[xo + 1], ax, xs[xo + 3]
    out[oo + 3], out[oo + 4], out[oo + 5] = ay, xs[xo + 5], az


@inner
def rotational_deriv_nb(xe, xo, u2, u3, u4, omega_r, p, out, oo):
    """d/dt x^eta for one quad: reads xe[xo:xo+6], writes out[oo:oo+6]."""
    a1, a2, a3 = rotational_accel_nb(xe[xo + 1], xe[xo + 3], xe[xo + 5], u2, u3, u4, omega_r, p)
    out[oo], out[oo + 1], out[oo + 2] = xe[xo + 1], a1, xe[xo + 3]
    out[oo + 3], out[oo + 4], out[oo + 5] = a2, xe[xo + 5], a3


@inner
def gyro_speed_nb(u1, u2, u3, u4, p):
    """Omega_r for the gyroscopic term: ``rotor_speed_sum_nb``, or 0 when J_r = 0 (no square roots)."""
    return rotor_speed_sum_nb(u1, u2, u3, u4, p) if p[P_JR] != 0.0 else 0.0


@inner
def deriv12_nb(s, u1, u2, u3, u4, omega_r, p, wx, wy, wz):
    """d/dt state of one quad as a 12-tuple; s a 12-tuple (or (12,) array), Omega_r given."""
    ux, uy, uz = thrust_direction_nb(s[PHI], s[THETA], s[PSI])
    ax, ay, az = translational_accel_nb(s[1], s[3], s[5], u1, ux, uy, uz, p, wx, wy, wz)
    a1, a2, a3 = rotational_accel_nb(s[7], s[9], s[11], u2, u3, u4, omega_r, p)
    return (s[1], ax, s[3], ay, s[5], az, s[7], a1, s[9], a2, s[11], a3)


@inner
def _axpy12(s, a, k):
    return (s[0] + a * k[0], s[1] + a * k[1], s[2] + a * k[2], s[3] + a * k[3], s[4] + a * k[4],
            s[5] + a * k[5], s[6] + a * k[6], s[7] + a * k[7], s[8] + a * k[8], s[9] + a * k[9],
            s[10] + a * k[10], s[11] + a * k[11])


@inner
def rk4_12_nb(s, u1, u2, u3, u4, omega_r, p, wx, wy, wz, h):
    """One RK4 step of length h [s] of one quad in registers: 12-tuple in, 12-tuple out.

    It and ``deriv12_nb`` / ``_axpy12`` are compiled functions of their own, which LLVM inlines (the
    machine code is the same as with numba's ``inline="always"``, which would copy and retype four
    derivative bodies per RK4 step in every caller: ~1 s more of the first compile)."""
    k1 = deriv12_nb(s, u1, u2, u3, u4, omega_r, p, wx, wy, wz)
    k2 = deriv12_nb(_axpy12(s, 0.5 * h, k1), u1, u2, u3, u4, omega_r, p, wx, wy, wz)
    k3 = deriv12_nb(_axpy12(s, 0.5 * h, k2), u1, u2, u3, u4, omega_r, p, wx, wy, wz)
    k4 = deriv12_nb(_axpy12(s, h, k3), u1, u2, u3, u4, omega_r, p, wx, wy, wz)
    c = h / 6.0
    return (s[0] + c * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]),
            s[1] + c * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]),
            s[2] + c * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2]),
            s[3] + c * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3]),
            s[4] + c * (k1[4] + 2.0 * k2[4] + 2.0 * k3[4] + k4[4]),
            s[5] + c * (k1[5] + 2.0 * k2[5] + 2.0 * k3[5] + k4[5]),
            s[6] + c * (k1[6] + 2.0 * k2[6] + 2.0 * k3[6] + k4[6]),
            s[7] + c * (k1[7] + 2.0 * k2[7] + 2.0 * k3[7] + k4[7]),
            s[8] + c * (k1[8] + 2.0 * k2[8] + 2.0 * k3[8] + k4[8]),
            s[9] + c * (k1[9] + 2.0 * k2[9] + 2.0 * k3[9] + k4[9]),
            s[10] + c * (k1[10] + 2.0 * k2[10] + 2.0 * k3[10] + k4[10]),
            s[11] + c * (k1[11] + 2.0 * k2[11] + 2.0 * k3[11] + k4[11]))


@inner
def load12_nb(a):
    """(12,) array -> 12-tuple."""
    return (a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7], a[8], a[9], a[10], a[11])


@inner
def store12_nb(s, a):
    """12-tuple -> (12,) array a."""
    a[0], a[1], a[2], a[3], a[4], a[5] = s[0], s[1], s[2], s[3], s[4], s[5]
    a[6], a[7], a[8], a[9], a[10], a[11] = s[6], s[7], s[8], s[9], s[10], s[11]


@inner
def add_noise12_nb(s, nz, i):
    """Add the velocity increments nz[i] = [xdot, ydot, zdot, phidot, thetadot, psidot] to a 12-tuple."""
    return (s[0], s[1] + nz[i, 0], s[2], s[3] + nz[i, 1], s[4], s[5] + nz[i, 2],
            s[6], s[7] + nz[i, 3], s[8], s[9] + nz[i, 4], s[10], s[11] + nz[i, 5])


@inner
def full_deriv_nb(s, u, p, wind, out):
    """d/dt state for one quad; s (12,), u (4,), wind (3,), out (12,) in place."""
    d = deriv12_nb(s, u[0], u[1], u[2], u[3], gyro_speed_nb(u[0], u[1], u[2], u[3], p), p,
                   wind[0], wind[1], wind[2])
    store12_nb(d, out)


@inner
def zoh_quad_nb(x, u, p, wind, noise, h, n_sub, out):
    """Zero-order hold of one quad: x (12,) -> out (12,) after n_sub RK4 steps of h [s] with
    u (4,) held; wind (n_sub, 3) held over each substep; noise (n_sub, 6) added after each
    substep (skipped when it has 0 rows). x and out may be the same array."""
    s = load12_nb(x)
    u1, u2, u3, u4 = u[0], u[1], u[2], u[3]
    om = gyro_speed_nb(u1, u2, u3, u4, p)  # inputs are held: once per period, not per derivative
    noisy = noise.shape[0] > 0
    for i in range(n_sub):
        s = rk4_12_nb(s, u1, u2, u3, u4, om, p, wind[i, 0], wind[i, 1], wind[i, 2], h)
        if noisy:
            s = add_noise12_nb(s, noise, i)
    store12_nb(s, out)


@njit(**JIT)
def zoh_kernel(states, u, p, wind, noise, h, n_sub, out):
    """states (B, 12), u (B, 4), wind (B, n_sub, 3), noise (B, n_sub, 6) or (B, 0, 6) -> out (B, 12)."""
    for b in range(states.shape[0]):
        zoh_quad_nb(states[b], u[b], p, wind[b], noise[b], h, n_sub, out[b])


@inner
def subsystem_deriv_nb(kind, xs, us, p, omega_r, wind, out):
    """d/dt of one subsystem state xs (6,) for its inputs us (3,); out (6,) in place.

    Translational: ``us = [U1, u_x, u_y]`` with ``u_z = sqrt(1 - u_x^2 - u_y^2)``.
    Rotational: ``us = [U2, U3, U4]`` with the rotor speed sum ``omega_r`` held.
    """
    if kind == TRANSLATIONAL_KIND:
        translational_deriv_nb(xs, 0, us[0], us[1], us[2], vertical_input_nb(us[1], us[2]), p, wind, out, 0)
    else:
        rotational_deriv_nb(xs, 0, us[0], us[1], us[2], omega_r, p, out, 0)


@njit(**JIT)
def _sub_deriv_kernel(kind, xs, us, p, omega_r, wind, out):
    for b in range(xs.shape[0]):
        subsystem_deriv_nb(kind, xs[b], us[b], p, omega_r, wind, out[b])


@inner
def subsystem_rk4_nb(kind, xs, us, p, h, omega_r, wind, out, k):
    """One RK4 step of one subsystem (6 states, 3 inputs); k (5, 6) scratch."""
    subsystem_deriv_nb(kind, xs, us, p, omega_r, wind, k[0])
    for j in range(6):
        k[4, j] = xs[j] + 0.5 * h * k[0, j]
    subsystem_deriv_nb(kind, k[4], us, p, omega_r, wind, k[1])
    for j in range(6):
        k[4, j] = xs[j] + 0.5 * h * k[1, j]
    subsystem_deriv_nb(kind, k[4], us, p, omega_r, wind, k[2])
    for j in range(6):
        k[4, j] = xs[j] + h * k[2, j]
    subsystem_deriv_nb(kind, k[4], us, p, omega_r, wind, k[3])
    for j in range(6):
        out[j] = xs[j] + h / 6.0 * (k[0, j] + 2.0 * k[1, j] + 2.0 * k[2, j] + k[3, j])


@njit(**JIT)
def _sub_rollout_kernel(kind, x0, useq, p, h, n_sub, omega_r, wind, out):
    k = np.empty((5, 6))
    x = np.empty(6)
    for b in range(x0.shape[0]):  # element loops, not slice assignments (those compile shape-error formatting)
        for j in range(6):
            x[j] = x0[b, j]
        for t in range(useq.shape[1]):
            # one call site per subsystem with a literal kind: the specializations the MPC's fused rollout
            # uses (agents.mpc.cost._rollout_leaf), each without the other subsystem's branch
            if kind == TRANSLATIONAL_KIND:
                for _ in range(n_sub):
                    subsystem_rk4_nb(0, x, useq[b, t], p, h, omega_r, wind, x, k)
            else:
                for _ in range(n_sub):
                    subsystem_rk4_nb(1, x, useq[b, t], p, h, omega_r, wind, x, k)
            for j in range(6):
                out[b, t, j] = x[j]


@njit(**JIT)
def _deriv_kernel(states, u, p, wind, out):
    for b in range(states.shape[0]):
        full_deriv_nb(states[b], u[b], p, wind[b], out[b])


# ---------------------------------------------------------------- numpy front ends


def _packed(params: QuadParams | np.ndarray, effects: PlantEffects | None) -> np.ndarray:
    """The packed parameter vector, read-only (the type the MPC's fused kernels pass: one specialization)."""
    if isinstance(params, QuadParams):
        return readonly(pack(params, effects))
    if effects is not None:
        raise ValueError("pass effects together with QuadParams, not with a packed vector")
    return readonly(params)


def readonly(a) -> np.ndarray:
    """``a`` as a C-contiguous float64 array, or a read-only view of it (no copy when it already is one)."""
    a = np.ascontiguousarray(a, dtype=np.float64)
    if a.flags.writeable:
        a = a.view()
        a.flags.writeable = False
    return a


def writable(a, shape: tuple[int, ...] | None = None) -> np.ndarray:
    """``a`` (broadcast to ``shape`` if given) as a writable C-contiguous float64 array, copied only when
    needed: the kernels then always see the same array type (a read-only or non-contiguous array is
    another numba type, compiled again)."""
    a = np.asarray(a, dtype=np.float64)
    if shape is not None and a.shape != shape:
        a = np.broadcast_to(a, shape)
    a = np.ascontiguousarray(a)
    return a if a.flags.writeable else a.copy()


def flat_batch(a: np.ndarray, batch: tuple[int, ...], width: int) -> np.ndarray:
    """``a`` broadcast to ``batch + (width,)`` as a writable C-contiguous float64 ``(prod(batch), width)`` array."""
    return writable(a, batch + (width,)).reshape(-1, width)


def flat_disturbances(batch: tuple[int, ...], n_substeps: int, wind_mps=None, noise=None):
    """Wind ``(n, n_substeps, 3)`` and noise ``(n, n_substeps, 6)`` (``(n, 0, 6)`` when None)
    flattened over ``batch`` for the compiled kernels; ``n = prod(batch)``. ``wind_mps`` is
    ``(..., 3)`` held over the period, or ``(*batch, n_substeps, 3)`` (all dims given) per substep."""
    n = int(np.prod(batch))
    w = np.zeros(3) if wind_mps is None else np.asarray(wind_mps, np.float64)
    if w.ndim != len(batch) + 2:  # held over the period
        w = np.broadcast_to(w, batch + (3,))[..., None, :]
    w = writable(w, batch + (n_substeps, 3)).reshape(n, n_substeps, 3)
    if noise is None:
        return w, np.zeros((n, 0, 6))
    return w, writable(noise, batch + (n_substeps, 6)).reshape(n, n_substeps, 6)


def derivative(
    state: np.ndarray,
    u: np.ndarray,
    params: QuadParams | np.ndarray,
    effects: PlantEffects | None = None,
    wind_mps: np.ndarray | None = None,
) -> np.ndarray:
    """d/dt state, ``(..., 12)``, of the full model for inputs ``u (..., 4)``."""
    state = np.asarray(state, dtype=np.float64)
    batch = np.broadcast_shapes(state.shape[:-1], np.shape(u)[:-1])
    w = np.zeros(3) if wind_mps is None else wind_mps
    out = np.empty((int(np.prod(batch)), STATE_DIM))
    p = _packed(params, effects)
    _deriv_kernel(flat_batch(state, batch, STATE_DIM), flat_batch(u, batch, INPUT_DIM), p, flat_batch(w, batch, 3), out)
    return out.reshape(batch + (STATE_DIM,))


def step(
    state: np.ndarray,
    u: np.ndarray,
    params: QuadParams | np.ndarray,
    dt_s: float,
    n_substeps: int = 1,
    effects: PlantEffects | None = None,
    wind_mps: np.ndarray | None = None,
    noise: np.ndarray | None = None,
) -> np.ndarray:
    """Advance ``state (..., 12)`` by ``dt_s`` with ``u (..., 4)`` held (zero-order hold).

    The period is split into ``n_substeps`` RK4 steps of ``h = dt_s / n_substeps``.
    ``wind_mps (..., 3)`` is held over the period, ``(*batch, n_substeps, 3)`` over each
    substep. ``noise (..., n_substeps, 6)`` are velocity increments
    ``[xdot, ydot, zdot, phidot, thetadot, psidot]`` added after each substep (see
    ``disturbances``). Returns the new ``(..., 12)`` state.
    """
    if n_substeps < 1 or not dt_s > 0:
        raise ValueError(f"need dt_s > 0 and n_substeps >= 1, got {dt_s}, {n_substeps}")
    state = np.asarray(state, dtype=np.float64)
    batch = np.broadcast_shapes(state.shape[:-1], np.shape(u)[:-1])
    w, nz = flat_disturbances(batch, n_substeps, wind_mps, noise)
    out = np.empty((len(w), STATE_DIM))
    zoh_kernel(
        flat_batch(state, batch, STATE_DIM), flat_batch(u, batch, INPUT_DIM), _packed(params, effects),
        w, nz, dt_s / n_substeps, n_substeps, out,
    )
    return out.reshape(batch + (STATE_DIM,))


def _rollout_args(kind, x0, u_seq, params, dt_s, n_substeps, omega_r, wind_mps=None) -> tuple[tuple, tuple]:
    """``(batch + (H, 6), the kernel's arguments)`` of a subsystem rollout."""
    x0 = np.asarray(x0, dtype=np.float64)
    u_seq = np.asarray(u_seq, dtype=np.float64)
    if x0.shape[-1] != 6 or u_seq.shape[-1] != 3 or u_seq.ndim < 2:
        raise ValueError(f"need x0 (..., 6) and u_seq (..., H, 3), got {x0.shape} and {u_seq.shape}")
    batch = np.broadcast_shapes(x0.shape[:-1], u_seq.shape[:-2])
    horizon = u_seq.shape[-2]
    n = int(np.prod(batch))
    us = writable(u_seq, batch + (horizon, 3)).reshape(n, horizon, 3)
    w = np.zeros(3) if wind_mps is None else writable(np.reshape(wind_mps, 3))
    args = (kind, flat_batch(x0, batch, 6), us, _packed(params, None), dt_s / n_substeps, n_substeps, omega_r, w,
            np.empty((n, horizon, 6)))
    return batch + (horizon, 6), args


def _subsystem_rollout(kind, x0, u_seq, params, dt_s, n_substeps, omega_r, wind_mps=None):
    shape, args = _rollout_args(kind, x0, u_seq, params, dt_s, n_substeps, omega_r, wind_mps)
    _sub_rollout_kernel(*args)
    return args[-1].reshape(shape)


def rollout_specs() -> list[tuple]:
    """``[(dispatcher, args)]`` of the subsystem rollouts' kernel (``quad_formation_env.warmup``)."""
    return [(_sub_rollout_kernel, _rollout_args(TRANSLATIONAL_KIND, np.zeros(6), np.zeros((1, 3)), np.zeros(15), 1.0,
                                                1, 0.0)[1])]


def translational_rollout(x0, u_seq, params, dt_s: float, n_substeps: int = 1, wind_mps=None) -> np.ndarray:
    """Predict x^zeta: ``x0 (..., 6)``, ``u_seq (..., H, 3)`` of ``[U1, u_x, u_y]`` each held
    ``dt_s`` -> ``(..., H, 6)`` states at the end of each period. No noise; a constant ``wind_mps (3,)``
    (default none) acts through the drag coefficients of a packed ``params``."""
    return _subsystem_rollout(TRANSLATIONAL_KIND, x0, u_seq, params, dt_s, n_substeps, 0.0, wind_mps)


def rotational_rollout(x0, u_seq, params, dt_s: float, n_substeps: int = 1, omega_r: float = 0.0) -> np.ndarray:
    """Predict x^eta: ``x0 (..., 6)``, ``u_seq (..., H, 3)`` of ``[U2, U3, U4]`` -> ``(..., H, 6)``.
    ``omega_r`` is the held rotor speed sum for the gyroscopic term (0 for the nominal model)."""
    return _subsystem_rollout(ROTATIONAL_KIND, x0, u_seq, params, dt_s, n_substeps, omega_r)


def _subsystem_derivative(kind, x, u, params, effects, omega_r, wind_mps):
    x = np.asarray(x, dtype=np.float64)
    u = np.asarray(u, dtype=np.float64)
    if x.shape[-1] != 6 or u.shape[-1] != 3:
        raise ValueError(f"need x (..., 6) and u (..., 3), got {x.shape} and {u.shape}")
    batch = np.broadcast_shapes(x.shape[:-1], u.shape[:-1])
    out = np.empty((int(np.prod(batch)), 6))
    w = np.zeros(3) if wind_mps is None else np.asarray(wind_mps, dtype=np.float64).reshape(3)
    _sub_deriv_kernel(kind, flat_batch(x, batch, 6), flat_batch(u, batch, 3), _packed(params, effects), omega_r, w, out)
    return out.reshape(batch + (6,))


def translational_derivative(x_zeta, u_zeta, params, effects: PlantEffects | None = None, wind_mps=None):
    """d/dt x^zeta ``(..., 6)`` for ``u^zeta = [U1, u_x, u_y] (..., 3)`` and a ``(3,)`` wind.

    Test oracle: the closed translational subsystem the MPC predicts with, checked against
    the full ``derivative`` (tests/unit/test_dynamics.py); no production caller."""
    return _subsystem_derivative(TRANSLATIONAL_KIND, x_zeta, u_zeta, params, effects, 0.0, wind_mps)


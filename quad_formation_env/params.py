"""Model parameters (paper Table 1), limits (Table 2) and plant effects.

All three are frozen dataclasses: one default, in one place. ``QuadParams`` and
``Limits`` are public knowledge a model-based controller may use; ``PlantEffects``
describes how the simulated plant differs from the nominal model and is never
handed to policies.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

GRAVITY_MPS2 = 9.81


def _check_finite(obj: object) -> None:
    for f in dataclasses.fields(obj):  # type: ignore[arg-type]
        value = np.asarray(getattr(obj, f.name), dtype=float)
        if not np.all(np.isfinite(value)):
            raise ValueError(f"{type(obj).__name__}.{f.name} must be finite, got {value}")


@dataclass(frozen=True)
class QuadParams:
    """Nominal quadrotor parameters (Table 1). SI units."""

    mass_kg: float = 2.14
    """Total mass m [kg]."""
    arm_m: float = 0.24
    """Arm length l [m]; torques U2, U3 act through it."""
    ixx: float = 1.25
    """Moment of inertia about body x [kg m^2]."""
    iyy: float = 1.25
    """Moment of inertia about body y [kg m^2]."""
    izz: float = 2.5
    """Moment of inertia about body z [kg m^2]."""
    thrust_factor: float = 0.3
    """Thrust factor b [N s^2]: U1 = b sum(Omega^2)."""
    drag_factor: float = 0.014
    """Rotor drag factor d [N m s^2]: U4 = d(Omega2^2 + Omega4^2 - Omega1^2 - Omega3^2)."""
    gravity_mps2: float = GRAVITY_MPS2
    """Gravity g [m/s^2] along -z."""

    def __post_init__(self) -> None:
        _check_finite(self)
        for name in ("mass_kg", "arm_m", "ixx", "iyy", "izz", "thrust_factor", "drag_factor"):
            if getattr(self, name) <= 0:
                raise ValueError(f"QuadParams.{name} must be > 0, got {getattr(self, name)}")
        if self.gravity_mps2 < 0:
            raise ValueError(f"QuadParams.gravity_mps2 must be >= 0, got {self.gravity_mps2}")

    @property
    def hover_thrust_n(self) -> float:
        """U1 that balances gravity, m g [N]."""
        return self.mass_kg * self.gravity_mps2


@dataclass(frozen=True)
class Limits:
    """State constraints and input limits (Table 2). Angles in rad, rates in rad/s.

    Input limits are hard (the env clips); state limits are constraints the env
    reports as violations. |phi| or |theta| beyond ``tilt_crash_rad`` is a crash.
    """

    roll_pitch_rad: float = math.pi / 2
    """|phi|, |theta| bound."""
    yaw_rad: float = math.pi
    """|psi| bound."""
    rate_radps: float = 1.0
    """|phidot|, |thetadot|, |psidot| bound."""
    u1_n: tuple[float, float] = (0.0, 60.0)
    """Total thrust U1 range [N]."""
    u2_nm: tuple[float, float] = (-50.0, 50.0)
    """Roll torque input U2 range."""
    u3_nm: tuple[float, float] = (-50.0, 50.0)
    """Pitch torque input U3 range."""
    u4_nm: tuple[float, float] = (-10.0, 10.0)
    """Yaw torque input U4 range."""
    tilt_crash_rad: float = math.pi / 2
    """Tilt beyond which the quad has crashed."""

    def __post_init__(self) -> None:
        _check_finite(self)
        for name in ("u1_n", "u2_nm", "u3_nm", "u4_nm"):
            lo, hi = getattr(self, name)
            if not lo < hi:
                raise ValueError(f"Limits.{name} needs low < high, got {(lo, hi)}")
        for name in ("roll_pitch_rad", "yaw_rad", "rate_radps", "tilt_crash_rad"):
            if getattr(self, name) <= 0:
                raise ValueError(f"Limits.{name} must be > 0")

    @property
    def u_low(self) -> np.ndarray:
        """(4,) lower input bounds [U1, U2, U3, U4]."""
        return np.array([self.u1_n[0], self.u2_nm[0], self.u3_nm[0], self.u4_nm[0]])

    @property
    def u_high(self) -> np.ndarray:
        """(4,) upper input bounds [U1, U2, U3, U4]."""
        return np.array([self.u1_n[1], self.u2_nm[1], self.u3_nm[1], self.u4_nm[1]])

    @property
    def attitude_high(self) -> np.ndarray:
        """(3,) bounds on |phi|, |theta|, |psi| [rad]."""
        return np.array([self.roll_pitch_rad, self.roll_pitch_rad, self.yaw_rad])


@dataclass(frozen=True)
class PlantEffects:
    """What the true plant has and the nominal model lacks. All off = nominal plant.

    Translational drag acts on the air-relative velocity, ``F = -k_t * (v - wind)``;
    rotational drag is ``tau = -k_r * omega``; rotor gyroscopic coupling adds
    ``-J_r Omega_r thetadot / Ixx`` to phiddot and ``+J_r Omega_r phidot / Iyy`` to
    thetaddot with ``Omega_r = Omega2 + Omega4 - Omega1 - Omega3`` recovered from the
    inputs through b and d. Wind is a steady mean plus an Ornstein-Uhlenbeck gust
    shared by the whole swarm (one air mass). Mass and inertia of the plant are the
    nominal ones times the scale factors.
    """

    translational_drag_nspm: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """k_t per axis [N s/m]."""
    rotational_drag_nmsprad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """k_r per axis [N m s/rad]."""
    rotor_inertia_kgm2: float = 0.0
    """J_r of one rotor [kg m^2] for the gyroscopic coupling."""
    wind_mean_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Steady wind velocity in the earth frame [m/s]."""
    gust_std_mps: float = 0.0
    """Stationary standard deviation of each gust component [m/s]."""
    gust_tau_s: float = 2.0
    """Gust correlation time [s]."""
    mass_scale: float = 1.0
    """Plant mass = nominal mass * mass_scale."""
    inertia_scale: float = 1.0
    """Plant inertia = nominal inertia * inertia_scale."""

    def __post_init__(self) -> None:
        _check_finite(self)
        if min(self.translational_drag_nspm) < 0 or min(self.rotational_drag_nmsprad) < 0:
            raise ValueError("PlantEffects drag coefficients must be >= 0")
        if self.rotor_inertia_kgm2 < 0 or self.gust_std_mps < 0:
            raise ValueError("PlantEffects.rotor_inertia_kgm2 and gust_std_mps must be >= 0")
        if self.gust_tau_s <= 0 or self.mass_scale <= 0 or self.inertia_scale <= 0:
            raise ValueError("PlantEffects.gust_tau_s, mass_scale, inertia_scale must be > 0")

    @classmethod
    def paper(cls) -> PlantEffects:
        """The moderate, physically plausible set the paper preset turns on."""
        return cls(
            translational_drag_nspm=(0.25, 0.25, 0.35),
            rotational_drag_nmsprad=(0.15, 0.15, 0.2),
            rotor_inertia_kgm2=0.05,
            wind_mean_mps=(1.0, 0.5, 0.0),
            gust_std_mps=0.8,
            gust_tau_s=2.0,
            mass_scale=1.1,
            inertia_scale=1.1,
        )

    def scaled(self, factor: float) -> PlantEffects:
        """Effects with every deviation from nominal multiplied by ``factor`` (>= 0)."""
        if factor < 0:
            raise ValueError(f"scale factor must be >= 0, got {factor}")
        mul = lambda v: tuple(factor * x for x in v)  # noqa: E731
        return dataclasses.replace(
            self,
            translational_drag_nspm=mul(self.translational_drag_nspm),
            rotational_drag_nmsprad=mul(self.rotational_drag_nmsprad),
            rotor_inertia_kgm2=factor * self.rotor_inertia_kgm2,
            wind_mean_mps=mul(self.wind_mean_mps),
            gust_std_mps=factor * self.gust_std_mps,
            mass_scale=max(1.0 + factor * (self.mass_scale - 1.0), 1e-3),
            inertia_scale=max(1.0 + factor * (self.inertia_scale - 1.0), 1e-3),
        )


@dataclass(frozen=True)
class Disturbance:
    """White-noise disturbance intensities (section 7.2).

    Over one reference period ``period_s`` the disturbance adds to each velocity
    component a zero-mean Gaussian increment of std ``translational_mps``
    (xdot, ydot, zdot) or ``rotational_radps`` (phidot, thetadot, psidot); a
    physics substep of length h gets std ``sigma * sqrt(h / period_s)``.
    """

    translational_mps: float = 0.5
    """Std of the increment of xdot, ydot, zdot over one ``period_s`` [m/s]."""
    rotational_radps: float = 0.3
    """Std of the increment of phidot, thetadot, psidot over one ``period_s`` [rad/s]."""
    period_s: float = 0.25
    """Reference period T the intensities refer to [s] (the paper's sampling period)."""
    enabled: bool = True
    """False: no white noise at all."""

    def __post_init__(self) -> None:
        _check_finite(self)
        if self.translational_mps < 0 or self.rotational_radps < 0 or self.period_s <= 0:
            raise ValueError("Disturbance intensities must be >= 0 and period_s > 0")


# Layout of the packed parameter vector handed to the compiled kernel.
P_MASS, P_ARM, P_IXX, P_IYY, P_IZZ, P_B, P_D, P_G = range(8)
P_KT = slice(8, 11)
P_KR = slice(11, 14)
P_JR = 14
N_PACKED = 15


def pack(params: QuadParams, effects: PlantEffects | None = None) -> np.ndarray:
    """(15,) float64 vector of plant parameters; ``effects=None`` gives the nominal model."""
    e = effects or PlantEffects()
    v = np.zeros(N_PACKED)
    v[P_MASS] = params.mass_kg * e.mass_scale
    v[P_ARM] = params.arm_m
    v[P_IXX] = params.ixx * e.inertia_scale
    v[P_IYY] = params.iyy * e.inertia_scale
    v[P_IZZ] = params.izz * e.inertia_scale
    v[P_B] = params.thrust_factor
    v[P_D] = params.drag_factor
    v[P_G] = params.gravity_mps2
    v[P_KT] = e.translational_drag_nspm
    v[P_KR] = e.rotational_drag_nmsprad
    v[P_JR] = e.rotor_inertia_kgm2
    return v


@dataclass(frozen=True)
class AttitudeGains:
    """PD gains of the built-in attitude loop, in angular-acceleration units (scaled by the
    nominal inertia into torques): ``alpha = kp (ref - angle) - kd rate`` per axis
    (phi, theta, psi).

    The defaults give roll and pitch a natural frequency of 10 rad/s, critically damped, and
    yaw 7.1 rad/s (damping 1.06); with them the torques saturate at Table 2 for tilt errors
    above about 0.12 rad. How they were chosen is in the project's design notes.
    """

    kp: tuple[float, float, float] = (100.0, 100.0, 50.0)
    """Proportional gains (phi, theta, psi) [1/s^2]."""
    kd: tuple[float, float, float] = (20.0, 20.0, 15.0)
    """Derivative gains (phi, theta, psi) [1/s]."""
    max_tilt_rad: float = 0.6
    """Cap on the commanded tilt |phi_r|, |theta_r| [rad]."""
    max_rate_radps: float | None = None
    """If set, each angle error is clamped to ``max_rate kd / kp`` so the PD's implied rate setpoint
    ``(kp / kd) e`` stays within it (a P-angle / PD-rate cascade with a saturated rate setpoint)."""

    def __post_init__(self) -> None:
        if min(self.kp) < 0 or min(self.kd) < 0 or not 0 < self.max_tilt_rad < math.pi / 2:
            raise ValueError("AttitudeGains need kp, kd >= 0 and 0 < max_tilt_rad < pi/2")
        if self.max_rate_radps is not None and not self.max_rate_radps > 0:
            raise ValueError(f"AttitudeGains.max_rate_radps must be > 0 or None, got {self.max_rate_radps}")

    def vector(self) -> np.ndarray:
        """(10,) [kp_phi, kp_theta, kp_psi, kd_phi, kd_theta, kd_psi, max_tilt, error bound x 3 (inf: none)]."""
        kp, kd = np.asarray(self.kp, float), np.asarray(self.kd, float)
        if self.max_rate_radps is None:
            bound = np.full(3, np.inf)
        else:
            bound = np.where(kp > 0, self.max_rate_radps * kd / np.maximum(kp, 1e-300), np.inf)
        return np.array([*kp, *kd, self.max_tilt_rad, *bound])

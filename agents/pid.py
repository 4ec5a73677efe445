"""The cascaded PID baseline: ``CascadedPID``, its inner loop an option (``HIERARCHIES``).

Algorithm, per agent and control step (``dt = config.control_dt_s``, 0.25 s in the paper):

1. **Position PID** per axis, with the reference acceleration as feed-forward:
   ``a = a_ref + kp (r - p) + kd (v_ref - v) + I``, ``I += ki (r - p) dt``
   (the derivative acts on the velocity error, which the state measures directly).
2. **Thrust vector** ``f = m (a + g e_z)`` with the nominal mass, saturated in this order:
   vertical component into ``[m * min_lift_mps2, U1_max]``; horizontal part scaled so the
   tilt stays within ``max_tilt_rad``; then the horizontal part shrunk so ``|f| <= U1_max``
   (altitude has priority). ``U1 = |f|``, ``u_x = f_x / U1``, ``u_y = f_y / U1`` (eq. 1).
3. Over the built-in loop (``hierarchy="builtin"``) it stops here and outputs ``[U1, u_x, u_y]``;
   the env's attitude loop (``quad_formation_env.attitude``) closes the inner loop at the physics rate.
4. Otherwise (``"fast"``, ``"paper"``): eq. (1) inverted with ``psi_r`` (``dynamics.tilt_from_translational``)
   gives ``phi_c, theta_c``; an **attitude PID** on ``(phi_c, theta_c, psi_r)`` gives
   ``U2..U4``. It reuses ``attitude.attitude_torques`` (PD in angular-acceleration units,
   scaled by the nominal inertia and clipped to Table 2) with the integral folded into the
   reference: ``ref' = ref + I_att / kp`` gives ``kp e + I_att - kd rate``.

**Anti-windup** (both loops): conditional integration (clamping) — an axis does not integrate
while its output is saturated and the error pushes further into the saturation — plus a hard
bound on each integral's contribution (``integral_limit``, in the loop's acceleration units).
**Saturation**: every output is clipped to Table 2 (``config.limits``); u_x, u_y to ``[-1, 1]``.

Observations are read only through ``ObservationLayout`` names: ``state``, ``ref_position``,
``ref_velocity``, ``ref_acceleration`` and ``attitude_ref`` (its psi_r). NaN or inf in an
observation raises ``ValueError``; outputs are float32, finite and inside the action space.

**Gains** (``GAIN_SETS``; pick one with ``gains="name"`` or pass ``PositionGains`` /
``AttitudePIDGains``). All are fixed numbers designed for the paper's 4 Hz control rate
(``CONTROL_DT_S``); at a faster rate the same attitude gains act as a PD with natural
frequency 4 rad/s (re-deriving deadbeat gains there would saturate the torques).

- ``"tuned"`` (``"paper"`` default). Attitude: ``kp = (16, 16, 7.84)`` [1/s^2],
  ``kd = (6, 6, 4.62)`` [1/s], ``ki = 0``. Position: ``kp = 1.5`` [1/s^2], ``kd = 2.5`` [1/s],
  ``ki = (0.2, 0.2, 0.4)`` [1/s^3], integral bound (2, 2, 3) m/s^2, tilt cap 0.8 rad.
- ``"tuned_translational"`` (``"builtin"`` default, over the built-in attitude loop at
  100 Hz). Position: ``kp = 1.5``, ``kd = 3.0``, ``ki = (0.2, 0.2, 0.4)``, tilt cap 0.6 rad (the
  built-in loop's cap).
- ``"fast"`` (``"fast"`` default: position loop 4 Hz, attitude PID 20 Hz). Position: ``kp = 1.5``,
  ``kd = 2.5``, ``ki = (0.2, 0.2, 0.4)``, tilt cap 0.6 rad; attitude ``from_pole(0.4, 0.05,
  yaw_pole=0.6)`` (kp 144, kd 20.4 for roll and pitch).
- ``"fast_rate_limited"`` (preset ``pid/fast-rate-limited``): ``"fast"`` with the implied rate setpoint clamped
  to Table 2's 1 rad/s (``max_rate_radps``).
- ``"datagen"`` (``agents.lab.datagen``): gentle and rate-limited, to keep the training data inside
  Table 2: position ``kp = 0.6, kd = 1.6, ki = (0.1, 0.1, 0.2)``, tilt cap 0.4 rad; attitude
  poles at 0.3 with the rate setpoint clamped to 0.7 rad/s.

The attitude gains of ``"tuned"`` are deadbeat for the 4 Hz loop, a sampled double integrator
``angle'' = alpha`` with torques held over the period: ``AttitudePIDGains.from_pole`` places both
closed-loop poles at ``z = p`` with ``kp = (1 - p)^2 / T^2``, ``kd = (1 - p)(3 + p) / (2 T)``
(``p = 0``: 16 and 6 at 4 Hz; gain margin 4/3, so it tolerates a plant inertia up to 25 % below
nominal). The other gains come from grid searches on the tuning seeds (never the evaluation seeds
0-9); how each set was chosen, with its figures, is in the Design notes (docs/design.md), and
``quad-formation tune`` (docs/tuning.md) repeats such a search. The sets' scores on the evaluation
seeds: see the Results page (``docs/results.md``, ``quad-formation compare``).

The paper's ``k_p = 106.3, k_I = 530.9, k_D = 414.5`` do not fly this model at 4 Hz in any
unit reading tried (acceleration units; force units divided by the mass or by ``m g``; as
attitude gains the quads crash within 8 s; as position gains IAE 30-100 with tilts of 1.3 rad),
so they are not offered as an option.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from quad_formation_env.attitude import attitude_torques
from quad_formation_env.config import PublicConfig
from quad_formation_env.dynamics import tilt_from_translational, translational_inputs
from quad_formation_env.observations import ObservationLayout
from quad_formation_env.params import AttitudeGains
from quad_formation_env.state import ATTITUDE, POSITION, VELOCITY, wrap_angle

from .base import PolicyBase

Vec3 = tuple[float, float, float]


def _vec(name: str, value: Any, nonneg: bool = True) -> np.ndarray:
    v = np.asarray(value, dtype=float)
    if v.shape != (3,) or not np.all(np.isfinite(v)) or (nonneg and np.any(v < 0)):
        raise ValueError(f"{name} must be 3 finite{' non-negative' if nonneg else ''} numbers, got {value}")
    return v


@dataclass(frozen=True)
class PositionGains:
    """Outer-loop gains per axis (x, y, z), in acceleration units; defaults = the ``"tuned"`` set.

    ``a = a_ref + kp e + kd e_v + I``; ``kp`` [1/s^2], ``kd`` [1/s], ``ki`` [1/s^3].
    """

    kp: Vec3 = (1.5, 1.5, 1.5)
    kd: Vec3 = (2.5, 2.5, 2.5)
    ki: Vec3 = (0.2, 0.2, 0.4)
    integral_limit_mps2: Vec3 = (2.0, 2.0, 3.0)
    """Bound on |I| per axis [m/s^2] (anti-windup); covers a 10 % mass error (~1 m/s^2)."""
    max_tilt_rad: float = 0.8
    """Tilt cap of the commanded thrust direction [rad]."""
    min_lift_mps2: float = 3.0
    """Lower bound of the commanded vertical thrust per unit mass [m/s^2] (never cut to zero)."""

    def __post_init__(self) -> None:
        for name in ("kp", "kd", "ki", "integral_limit_mps2"):
            _vec(f"PositionGains.{name}", getattr(self, name))
        if not 0 < self.max_tilt_rad < math.pi / 2:
            raise ValueError(f"PositionGains.max_tilt_rad must be in (0, pi/2), got {self.max_tilt_rad}")
        if not self.min_lift_mps2 > 0:
            raise ValueError(f"PositionGains.min_lift_mps2 must be > 0, got {self.min_lift_mps2}")


@dataclass(frozen=True)
class AttitudePIDGains:
    """Inner-loop gains per angle (phi, theta, psi), in angular-acceleration units.

    ``alpha = kp e - kd rate + I``; ``kp`` [1/s^2] (must be > 0), ``kd`` [1/s], ``ki`` [1/s^3].
    Defaults = the ``"tuned"`` set: ``from_pole(0.0, 0.25, yaw_pole=0.3)`` (deadbeat roll and
    pitch at 4 Hz, yaw poles at 0.3).
    """

    kp: Vec3 = (16.0, 16.0, 7.84)
    kd: Vec3 = (6.0, 6.0, 4.62)
    ki: Vec3 = (0.0, 0.0, 0.0)
    integral_limit_radps2: Vec3 = (1.0, 1.0, 1.0)
    """Bound on |I| per angle [rad/s^2] (anti-windup)."""
    max_rate_radps: float | None = None
    """If set, the angle error is clamped to ``max_rate * kd / kp`` so the PD's implied rate
    setpoint ``(kp / kd) e`` stays within it (keeps Table 2's rate bound under large commands)."""

    def __post_init__(self) -> None:
        for name in ("kp", "kd", "ki", "integral_limit_radps2"):
            _vec(f"AttitudePIDGains.{name}", getattr(self, name))
        if np.any(np.asarray(self.kp) <= 0):
            raise ValueError(f"AttitudePIDGains.kp must be > 0, got {self.kp}")
        if self.max_rate_radps is not None and not self.max_rate_radps > 0:
            raise ValueError(f"AttitudePIDGains.max_rate_radps must be > 0 or None, got {self.max_rate_radps}")

    @classmethod
    def from_pole(cls, pole: float, dt_s: float, yaw_pole: float | None = None, **kwargs: Any) -> AttitudePIDGains:
        """PD gains that put both poles of the sampled double integrator (period ``dt_s``,
        zero-order hold) at ``z = pole`` (0 <= pole < 1); ``kwargs`` set ``ki`` etc."""
        def gains(p: float) -> tuple[float, float]:
            if not 0 <= p < 1:
                raise ValueError(f"pole must be in [0, 1), got {p}")
            return (1 - p) ** 2 / dt_s**2, (1 - p) * (3 + p) / (2 * dt_s)

        (kp, kd), (kpy, kdy) = gains(pole), gains(pole if yaw_pole is None else yaw_pole)
        return cls(kp=(kp, kp, kpy), kd=(kd, kd, kdy), **kwargs)


@dataclass(frozen=True)
class GainSet:
    """A named tuning: outer-loop and attitude-loop gains."""

    position: PositionGains
    attitude: AttitudePIDGains


CONTROL_DT_S = 0.25
"""The control period the gain sets were designed and tuned for (the paper's 4 Hz)."""

TUNED_POSITION = PositionGains()
TUNED_ATTITUDE = AttitudePIDGains()
TUNED_TRANSLATIONAL = PositionGains(kp=(1.5, 1.5, 1.5), kd=(3.0, 3.0, 3.0), ki=(0.2, 0.2, 0.4), max_tilt_rad=0.6)
DATAGEN_POSITION = PositionGains(kp=(0.6, 0.6, 0.6), kd=(1.6, 1.6, 1.6), ki=(0.1, 0.1, 0.2), max_tilt_rad=0.4)
DATAGEN_ATTITUDE = AttitudePIDGains.from_pole(0.3, CONTROL_DT_S, yaw_pole=0.3, max_rate_radps=0.7)

FAST_POSITION = PositionGains(kp=(1.5, 1.5, 1.5), kd=(2.5, 2.5, 2.5), ki=(0.2, 0.2, 0.4), max_tilt_rad=0.6)
FAST_ATTITUDE = AttitudePIDGains.from_pole(0.4, 0.05, yaw_pole=0.6)
FAST_RATE_LIMITED_ATTITUDE = dataclasses.replace(FAST_ATTITUDE, max_rate_radps=1.0)

GAIN_SETS: dict[str, GainSet] = {
    "tuned": GainSet(TUNED_POSITION, TUNED_ATTITUDE),
    "tuned_translational": GainSet(TUNED_TRANSLATIONAL, TUNED_ATTITUDE),
    "datagen": GainSet(DATAGEN_POSITION, DATAGEN_ATTITUDE),
    "fast": GainSet(FAST_POSITION, FAST_ATTITUDE),
    "fast_rate_limited": GainSet(FAST_POSITION, FAST_RATE_LIMITED_ATTITUDE),
}
"""Named tunings (see the module docstring)."""

GAIN_LOOPS = {"position": PositionGains, "attitude": AttitudePIDGains}
PID_SETTINGS = tuple(f"{loop}.{f.name}" for loop, cls in GAIN_LOOPS.items() for f in dataclasses.fields(cls))
"""Gain settings ``CascadedPID(config, **settings)`` takes over its gain set: ``position.<field>`` of
``PositionGains``, ``attitude.<field>`` of ``AttitudePIDGains`` (``position.kp``, ``attitude.kd``...); a
per-axis field takes one number (every axis) or three."""


def gains_with(position: PositionGains, attitude: AttitudePIDGains,
               settings: dict[str, Any]) -> tuple[PositionGains, AttitudePIDGains]:
    """``position`` and ``attitude`` with ``settings`` (``PID_SETTINGS`` names); ``ValueError`` for an
    unknown name or a bad value."""
    unknown = sorted(set(settings) - set(PID_SETTINGS))
    if unknown:
        raise ValueError(f"unknown PID setting(s) {unknown}; valid: {list(PID_SETTINGS)}")
    out = {"position": position, "attitude": attitude}
    for loop in GAIN_LOOPS:
        fields = {}
        for key, value in settings.items():
            head, _, name = key.partition(".")
            if head != loop:
                continue
            current = getattr(out[loop], name)
            if isinstance(current, tuple) and not isinstance(value, (list, tuple)):
                value = (value,) * len(current)
            fields[name] = tuple(float(v) for v in value) if isinstance(value, (list, tuple)) else value
        if fields:
            out[loop] = dataclasses.replace(out[loop], **fields)
    return out["position"], out["attitude"]


# ---------------------------------------------------------------- pure array functions


def thrust_command(
    accel_mps2: np.ndarray, mass_kg: float, g: float, u1_max_n: float, gains: PositionGains
) -> tuple[np.ndarray, np.ndarray]:
    """Saturated thrust command for desired accelerations ``(n, 3)`` [m/s^2].

    Returns ``u_trans (n, 3) = [U1, u_x, u_y]`` [N, -, -] and the acceleration actually
    commanded after saturation ``(n, 3)`` (for anti-windup).
    """
    f = mass_kg * (np.asarray(accel_mps2, dtype=float) + np.array([0.0, 0.0, g]))
    fz = np.clip(f[:, 2], mass_kg * gains.min_lift_mps2, u1_max_n)
    fh = f[:, :2]
    h = np.linalg.norm(fh, axis=1)
    h_max = np.minimum(fz * math.tan(gains.max_tilt_rad), np.sqrt(np.maximum(u1_max_n**2 - fz**2, 0.0)))
    scale = np.where(h > h_max, h_max / np.maximum(h, 1e-12), 1.0)
    fh = fh * scale[:, None]
    u_trans = translational_inputs(np.column_stack([fh, fz]))
    achieved = np.column_stack([fh, fz]) / mass_kg - np.array([0.0, 0.0, g])
    return u_trans, achieved


def _integrate(integral: np.ndarray, rate: np.ndarray, dt_s: float, windup: np.ndarray,
               limit: np.ndarray) -> np.ndarray:
    """Conditional integration: axes with ``windup`` keep their value; result clamped to ``+-limit``."""
    return np.clip(np.where(windup, integral, integral + rate * dt_s), -limit, limit)


def position_pid(
    state: np.ndarray,
    ref_position: np.ndarray,
    ref_velocity: np.ndarray,
    ref_acceleration: np.ndarray,
    integral: np.ndarray,
    gains: PositionGains,
    config: PublicConfig,
    dt_s: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Outer loop for ``n`` quads: ``state (n, 12)``, references ``(n, 3)`` [m, m/s, m/s^2],
    ``integral (n, 3)`` [m/s^2], loop period ``dt_s`` (default the control period). Returns
    ``u_trans (n, 3) = [U1, u_x, u_y]`` and the new integral."""
    e = ref_position - state[:, POSITION]
    ev = ref_velocity - state[:, VELOCITY]
    raw = ref_acceleration + np.asarray(gains.kp) * e + np.asarray(gains.kd) * ev + integral
    p = config.params
    u_trans, achieved = thrust_command(raw, p.mass_kg, p.gravity_mps2, config.limits.u1_n[1], gains)
    excess = raw - achieved
    windup = (np.abs(excess) > 1e-9) & (np.sign(excess) == np.sign(e))
    new_integral = _integrate(integral, np.asarray(gains.ki) * e, dt_s or config.control_dt_s, windup,
                              np.asarray(gains.integral_limit_mps2))
    return u_trans, new_integral


def attitude_pid(
    state: np.ndarray, attitude_cmd_rad: np.ndarray, integral: np.ndarray, gains: AttitudePIDGains, config: PublicConfig
) -> tuple[np.ndarray, np.ndarray]:
    """Inner loop for ``n`` quads: ``state (n, 12)``, commanded ``(phi, theta, psi) (n, 3)`` [rad],
    ``integral (n, 3)`` [rad/s^2]. Returns torques ``[U2, U3, U4] (n, 3)`` (Table 2) and the new
    integral."""
    kp = np.asarray(gains.kp)
    pd = AttitudeGains(kp=gains.kp, kd=gains.kd, max_rate_radps=None)  # the clamp is applied here
    angle = state[:, ATTITUDE]
    e = attitude_cmd_rad - angle
    e[:, 2] = wrap_angle(e[:, 2])
    e_used = e
    if gains.max_rate_radps is not None:
        bound = gains.max_rate_radps * np.asarray(gains.kd) / kp
        e_used = np.clip(e, -bound, bound)
    torques = attitude_torques(state, angle + e_used + integral / kp, config.params, config.limits, pd)
    lim = config.limits
    low, high = lim.u_low[1:], lim.u_high[1:]
    windup = ((torques >= high) & (e > 0)) | ((torques <= low) & (e < 0))
    new_integral = _integrate(integral, np.asarray(gains.ki) * e, config.control_dt_s, windup,
                              np.asarray(gains.integral_limit_radps2))  # at the env's (attitude loop's) rate
    return torques, new_integral


# ---------------------------------------------------------------- policies


HIERARCHIES: dict[str, dict[str, Any]] = {
    "builtin": {"action_mode": "translational", "control_hz": None, "outer_hz": None, "gains": "tuned_translational"},
    "fast": {"action_mode": "thrust_torque", "control_hz": 20.0, "outer_hz": 1.0 / CONTROL_DT_S, "gains": "fast"},
    "paper": {"action_mode": "thrust_torque", "control_hz": None, "outer_hz": None, "gains": "tuned"},
}
"""Inner loops of ``CascadedPID``: the env's action mode, the control rate it needs (None: the scenario's),
the position loop's rate (None: every control step) and the default gain set.

- ``"builtin"``: the position PID alone outputs ``[U1, u_x, u_y]``; the env's built-in attitude loop
  closes the inner loop at the physics rate.
- ``"fast"``: position PID at 4 Hz, held over 5 steps of the attitude PID at 20 Hz.
- ``"paper"``: both loops at the control rate (the paper's 4 Hz)."""


class CascadedPID(PolicyBase):
    """Cascaded PID (module docstring): position PID -> eq. (1) inverted -> attitude PID, or the
    position PID over the env's built-in attitude loop.

    Args:
        config: the env's ``public_config`` (built for ``env_overrides(hierarchy=...)``).
        hierarchy: a ``HIERARCHIES`` name (default ``"builtin"``).
        gains: a ``GAIN_SETS`` name (default: the hierarchy's).
        position_gains: ``PositionGains`` that replace the set's position-loop gains.
        attitude_gains: ``AttitudePIDGains`` that replace the set's attitude-loop gains.
        **settings: single gains over those (``PID_SETTINGS``: ``position.kp``, ``attitude.kd``, ...;
            ``quad-formation tune`` writes its results so).

    Outputs ``[U1, u_x, u_y]`` (``"builtin"``) or ``[U1..U4]``, float32, inside the action space.
    ``diagnostics["u_translational"]`` holds the last ``(n_live, 3)`` ``[U1, u_x, u_y]`` command.
    """

    name = "pid"
    override_names = PID_SETTINGS
    """What ``**settings`` takes (``agents.cli.options.policy_arg_names`` checks ``--policy-arg`` against it)."""

    def __init__(
        self,
        config: PublicConfig,
        hierarchy: str = "builtin",
        gains: str | None = None,
        position_gains: PositionGains | None = None,
        attitude_gains: AttitudePIDGains | None = None,
        **settings: Any,
    ) -> None:
        super().__init__(config)
        loop = _hierarchy(hierarchy)
        self.check_env(config, hierarchy=hierarchy)
        self.hierarchy = hierarchy
        self.outer_hz = loop["outer_hz"]
        name = loop["gains"] if gains is None else gains
        if name not in GAIN_SETS:
            raise ValueError(f"unknown gain set {name!r}; valid: {sorted(GAIN_SETS)}")
        self.gain_set = name
        self.position_gains = position_gains or GAIN_SETS[name].position
        self.attitude_gains = attitude_gains or GAIN_SETS[name].attitude
        self.position_gains, self.attitude_gains = gains_with(self.position_gains, self.attitude_gains, settings)
        lim = config.limits
        if hierarchy == "builtin":  # the built-in loop caps the tilt too
            cap = min(self.position_gains.max_tilt_rad, config.attitude_gains.max_tilt_rad)
            self.position_gains = dataclasses.replace(self.position_gains, max_tilt_rad=cap)
            self._low, self._high = np.array([lim.u1_n[0], -1.0, -1.0]), np.array([lim.u1_n[1], 1.0, 1.0])
        else:
            self._low, self._high = lim.u_low, lim.u_high
        self.layout = ObservationLayout(config.n_quads, config.preview_steps)
        self._slices = self.layout.slices
        self._agent_index = {a: i for i, a in enumerate(config.agents)}
        self.reset()

    @classmethod
    def resolve_kwargs(cls, hierarchy: str = "builtin", gains: str | None = None, **kwargs: Any) -> dict[str, Any]:
        """The keywords, checked (``ValueError`` for an unknown hierarchy or gain set) before any episode."""
        loop = _hierarchy(hierarchy)
        if gains is not None and gains not in GAIN_SETS:
            raise ValueError(f"unknown gain set {gains!r}; valid: {sorted(GAIN_SETS)}")
        settings = {k: v for k, v in kwargs.items() if k not in ("position_gains", "attitude_gains")}
        base = GAIN_SETS[gains or loop["gains"]]
        gains_with(kwargs.get("position_gains") or base.position, kwargs.get("attitude_gains") or base.attitude,
                   settings)
        return {"hierarchy": hierarchy, **({"gains": gains} if gains is not None else {}), **kwargs}

    @classmethod
    def search_space(cls, hierarchy: str = "builtin", gains: str | None = None, **kwargs: Any) -> dict:
        """What ``quad-formation tune`` searches (``agents.search.Param`` by label), around the preset's
        gains: position ``kp``, ``kd`` (every axis, x1/2 to x2, log), ``ki`` of x, y and of z (0 to 3x),
        the tilt cap (over the built-in loop at most its own cap, 0.6 rad, which bounds the tilt anyway)
        and, with an attitude PID of its own (``"fast"``, ``"paper"``), its roll / pitch ``kp`` and ``kd``."""
        from .search import Param, around, space_dict

        loop = _hierarchy(hierarchy)
        base = GAIN_SETS[gains or loop["gains"]]
        settings = {k: v for k, v in kwargs.items() if k not in ("position_gains", "attitude_gains")}
        pos, att = gains_with(kwargs.get("position_gains") or base.position,
                              kwargs.get("attitude_gains") or base.attitude, settings)
        ki = pos.ki
        params = [around("position.kp", pos.kp[0]), around("position.kd", pos.kd[0]),
                  Param("position.ki", 0.0, 3 * max(ki[0], 0.05), index=(0, 1), base=ki, shipped=ki[0]),
                  Param("position.ki", 0.0, 3 * max(ki[2], 0.05), index=(2,), base=ki, shipped=ki[2])]
        if hierarchy == "builtin":
            cap = min(pos.max_tilt_rad, 0.6)
            params.append(Param("position.max_tilt_rad", 0.3, 0.6, shipped=cap))
        else:
            params += [Param("position.max_tilt_rad", 0.4, 1.0, shipped=pos.max_tilt_rad),
                       around("attitude.kp", att.kp[0], index=(0, 1), base=att.kp),
                       around("attitude.kd", att.kd[0], index=(0, 1), base=att.kd)]
        return space_dict(params)

    @classmethod
    def env_overrides(cls, hierarchy: str = "builtin", **kwargs: Any) -> dict[str, Any]:
        """The action mode of the inner loop, and the control rate it needs."""
        loop = _hierarchy(hierarchy)
        out: dict[str, Any] = {"action_mode": loop["action_mode"]}
        if loop["control_hz"] is not None:
            out["control_hz"] = loop["control_hz"]
        return out

    @classmethod
    def loops(cls, hierarchy: str = "builtin", gains: str | None = None, **kwargs: Any) -> str:
        """Its loops and rates, one line."""
        loop = _hierarchy(hierarchy)
        if hierarchy == "builtin":
            return "position PID 4 Hz / built-in attitude PD 100 Hz"
        att = loop["control_hz"] or 4.0
        attitude = GAIN_SETS[gains or loop["gains"]].attitude
        clamp = f", rate setpoint <= {attitude.max_rate_radps:g} rad/s" if attitude.max_rate_radps else ""
        return f"position PID 4 Hz / attitude PID {att:g} Hz{clamp}"

    def reset(self, seed: int | None = None) -> None:
        """Clear the integrators (the PID draws no random numbers)."""
        super().reset(seed)
        n = self.config.n_quads
        ratio = 1.0 if self.outer_hz is None else self.config.control_hz / self.outer_hz
        if ratio < 1 or abs(ratio - round(ratio)) > 1e-9:
            raise ValueError(f"{type(self).__name__}: the control rate {self.config.control_hz:g} Hz must be a "
                             f"multiple of the position loop's {self.outer_hz:g} Hz (see env_overrides)")
        self.outer_every = int(round(ratio))
        self.outer_dt_s = self.outer_every * self.config.control_dt_s
        self.step_in_period = np.zeros(n, dtype=int)
        self.u_trans = np.tile([self.config.params.hover_thrust_n, 0.0, 0.0], (n, 1))
        self.position_integral = np.zeros((n, 3))
        """(N, 3) outer-loop integral terms [m/s^2]."""
        self.attitude_integral = np.zeros((n, 3))
        """(N, 3) attitude-loop integral terms [rad/s^2]."""

    def _part(self, obs: np.ndarray, name: str) -> np.ndarray:
        return obs[:, self._slices[name]]

    def _outer(self, observations: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray, list[str], np.ndarray]:
        obs, live = self.stack_observations(observations, self.config.agents)
        if not live:
            return obs, np.zeros((0, 3)), live, np.zeros(0, dtype=int)
        if obs.shape[1] != self.layout.size:
            raise ValueError(f"observations have {obs.shape[1]} entries, the layout expects {self.layout.size}")
        idx = np.array([self._agent_index[a] for a in live], dtype=int)
        part = self._part
        due = self.step_in_period[idx] == 0
        if due.any():
            r = np.flatnonzero(due)
            self.u_trans[idx[r]], self.position_integral[idx[r]] = position_pid(
                part(obs, "state")[r], part(obs, "ref_position")[r], part(obs, "ref_velocity")[r],
                part(obs, "ref_acceleration")[r], self.position_integral[idx[r]], self.position_gains, self.config,
                dt_s=self.outer_dt_s,
            )
        self.step_in_period[idx] = (self.step_in_period[idx] + 1) % self.outer_every
        u_trans = self.u_trans[idx].copy()
        self.diagnostics["u_translational"] = u_trans
        return obs, u_trans, live, idx

    def act(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """``{agent: float32 action}`` for every agent in ``observations``."""
        obs, u_trans, live, idx = self._outer(observations)
        if not live:
            return {}
        if self.hierarchy == "builtin":
            return self._pack(live, u_trans)
        state = self._part(obs, "state")
        psi_r = self._part(obs, "attitude_ref")[:, 2]
        phi_c, theta_c = tilt_from_translational(u_trans[:, 1], u_trans[:, 2], psi_r)
        cmd = np.column_stack([phi_c, theta_c, psi_r])
        torques, self.attitude_integral[idx] = attitude_pid(state, cmd, self.attitude_integral[idx],
                                                            self.attitude_gains, self.config)
        return self._pack(live, np.column_stack([u_trans[:, 0], torques]))

    def _pack(self, live: list[str], actions: np.ndarray) -> dict[str, np.ndarray]:
        out = np.clip(np.nan_to_num(actions, nan=0.0), self._low, self._high).astype(np.float32)
        return {a: out[i] for i, a in enumerate(live)}


def _hierarchy(name: str) -> dict[str, Any]:
    if name not in HIERARCHIES:
        raise ValueError(f"unknown PID hierarchy {name!r}; valid: {sorted(HIERARCHIES)}")
    return HIERARCHIES[name]

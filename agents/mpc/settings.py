"""Settings of the hierarchical DE-MPC (``agents.mpc``): ``MPCConfig`` with one ``SubsystemSettings`` per
subsystem, the named hierarchies, the override names and the derived weights (move units, LQR terminal cost).

Hierarchies (``HIERARCHIES``). The translational DE-MPC always runs at the
paper's f_s = 4 Hz (``translational.hz``) with H_p = 3, H_u = 2 (eqs. 11, 13, 16); the inner loop is

- ``"builtin"`` (default): the env's built-in attitude loop at the physics rate (``translational``
  action mode); the MPC outputs ``[U1, u_x, u_y]``;
- ``"fast"``: a rotational DE-MPC (eqs. 12, 15) at ``rotational.hz`` (20 Hz) with its own horizon,
  DE budget, warm start and compiled cost; the env runs at that rate, the translational MPC
  every ``rotational.hz / translational.hz`` steps;
- ``"paper"``: the paper's literal hierarchy, both MPCs at 4 Hz with Table 3's budget and horizons,
  the "delay" tilt model, R = I, Table 2 rate penalties and no terminal cost.

Rate limits (``rate_limits``): eqs. (12b)/(15) constrain the rotational *outputs* (angles) only
(``"angles"``); ``"table2"`` also penalizes predicted Euler rates outside Table 2 (1 rad/s) with
the S-penalty. Only a rotational MPC has them (the built-in loop has none).

Setting names (``MPC_SETTINGS``, what ``HierarchicalMPC(config, **overrides)`` and ``--policy-arg`` take):
the shared ``MPCConfig`` fields (``rho``, ``inner_loop``, ...; ``translational`` and ``rotational`` take a
whole ``SubsystemSettings``), a subsystem's field as ``translational.<field>`` / ``rotational.<field>``
(``rotational.hz``, ``translational.q``), and the flat names of 0.2 (``FLAT_ALIASES``: ``q_translational``,
``rotational_hz``, ``pop_size``, ...), each the alias of one dotted name.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from quad_formation_env.config import PublicConfig

from .. import de

INNER_LOOPS = ("builtin", "mpc")
RATE_LIMITS = ("angles", "table2")
SUBSYSTEMS = ("translational", "rotational")
"""The subsystems, each with its ``SubsystemSettings`` (the ``MPCConfig`` field of that name)."""

FALLBACKS = ("hover", "previous", "best")
TILT_LAGS = ("none", "delay", "trapezoid", "step_response")
TILT_LAG_WEIGHTS = {"none": 1.0, "delay": 0.0, "trapezoid": 0.5}
"""``c1`` of the fixed tilt lags: period ``j``'s tilt is ``(1 - c1) t_start + c1 u(k+j)``, ``t_start`` the tilt at
its start (measured for ``j = 0``, else ``u(k+j-1)``; ``cost.period_input``, ``lqr_terminal``). The
``"step_response"`` weight depends on the attitude loop: :func:`tilt_lag_weight`."""


def _triple(v: Any, ok) -> bool:
    """``v`` has three entries and ``ok`` holds for each."""
    try:
        return len(v) == 3 and all(ok(float(x)) for x in v)
    except (TypeError, ValueError):
        return False


@dataclass(frozen=True)
class SubsystemSettings:
    """Settings of one subsystem's DE-MPC: ``MPCConfig.translational`` (outputs the positions, inputs
    ``[U1, u_x, u_y]``) or ``MPCConfig.rotational`` (outputs the angles, inputs ``[U2, U3, U4]``).

    The defaults are Table 3 and section 7.2 (4 Hz, H_p = 3, H_u = 2, NP = NC = 50, Q = R = E = I, moves
    in the :func:`move_scale` units, no move limits); ``MPCConfig`` sets its own per subsystem.
    """

    hz: float = 4.0
    """Rate of this MPC [Hz]. Translational: the paper's f_s, the env's scenario grid; rotational (with
    ``inner_loop="mpc"``): a multiple of the translational rate."""
    horizon: int = 3
    """H_p, prediction horizon in this MPC's control periods (section 7.2)."""
    control_horizon: int = 2
    """H_u, inputs optimized; the last is held to H_p (section 7.2)."""
    pop_size: int = 50
    """NP, DE individuals per agent problem (Table 3)."""
    generations: int = 50
    """NC, DE generations per solve (Table 3), every period of this MPC (warm started, eq. 35, with
    ``MPCConfig.warm_start``)."""
    q: tuple[float, float, float] = (1.0, 1.0, 1.0)
    """Diagonal of Q on the output error: Q^zeta on the position error [1/m^2], Q^eta on the attitude
    error [1/rad^2] (Table 3: I)."""
    r: tuple[float, float, float] = (1.0, 1.0, 1.0)
    """Diagonal of R on the input moves, measured in ``du_scale`` units: R^zeta on the moves of
    [U1, u_x, u_y], R^eta on those of [U2, U3, U4] (Table 3: I)."""
    du_scale: tuple[float, float, float] | None = None
    """Units the R norm measures moves in: R applies to du / du_scale. None (default): :func:`move_scale`
    (translational: U1 moves by the altitude change they cause over one period, tilt moves relative to
    the tilt range; rotational: torque moves by the angle change over one period [rad]); (1, 1, 1): raw
    physical units (N and unitless tilts; N m), which Table 3 leaves implicit."""
    du_max: tuple[float, float, float] | None = None
    """Input-move limits per period, (11d) on [U1, u_x, u_y] or (12d) on [U2, U3, U4] (N, unitless
    tilt; N m); None: unconstrained (the paper gives none)."""
    compensation: tuple[float, float, float] = (1.0, 1.0, 1.0)
    """Diagonal of E in eq. (10) for this subsystem's outputs, the positions or the angles (paper: I)."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.hz) and self.hz > 0):
            raise ValueError(f"SubsystemSettings.hz must be finite and > 0, got {self.hz}")
        if int(self.horizon) != self.horizon or self.horizon < 1:
            raise ValueError(f"SubsystemSettings.horizon must be a positive integer, got {self.horizon}")
        if int(self.control_horizon) != self.control_horizon or not 1 <= self.control_horizon <= self.horizon:
            raise ValueError(f"SubsystemSettings.control_horizon must be an integer in [1, horizon={self.horizon}], "
                             f"got {self.control_horizon}")
        if int(self.pop_size) != self.pop_size or self.pop_size < 1:
            raise ValueError(f"SubsystemSettings.pop_size must be a positive integer, got {self.pop_size}")
        if int(self.generations) != self.generations or self.generations < 0:
            raise ValueError(f"SubsystemSettings.generations must be an integer >= 0, got {self.generations}")
        for name, v in (("q", self.q), ("r", self.r)):
            if not _triple(v, lambda x: math.isfinite(x) and x >= 0):
                raise ValueError(f"SubsystemSettings.{name} must be three finite values >= 0, got {v}")
        if not _triple(self.compensation, math.isfinite):
            raise ValueError(f"SubsystemSettings.compensation must be three finite values, got {self.compensation}")
        if self.du_scale is not None and not _triple(self.du_scale, lambda x: math.isfinite(x) and x > 0):
            raise ValueError(f"SubsystemSettings.du_scale must be None or three finite values > 0, got {self.du_scale}")
        if self.du_max is not None and not _triple(self.du_max, lambda x: x > 0):
            raise ValueError(f"SubsystemSettings.du_max must be None or three values > 0 (inf: that input "
                             f"unlimited), got {self.du_max}")
        for name in ("horizon", "control_horizon", "pop_size", "generations"):  # 3.0 (JSON) -> 3
            object.__setattr__(self, name, int(getattr(self, name)))


@dataclass(frozen=True)
class MPCConfig:
    """Settings of the hierarchical MPC (``agents.mpc``): the shared ones, and one ``SubsystemSettings``
    per subsystem (``translational``, ``rotational``).

    Defaults are the paper's Table 3 and section 7.2 (NP = NC = 50, Q = R = I, rho = 0.5,
    mu = lambda = alpha = 1, S = sigma = 1e5, H_p = 3, H_u = 2, E = I, psi_r from the public
    config) except the documented deviations ``tilt_lag``, ``q_velocity``, ``q_rate``, the move
    units ``du_scale`` of each subsystem, ``translational.r``, ``max_tilt_rad``, the terminal cost, and
    the multi-rate hierarchy (``inner_loop``, ``rotational``; see the module and ``agents.mpc``
    docstrings for why).
    """

    translational: SubsystemSettings = field(default_factory=lambda: SubsystemSettings(r=(1.0, 3.0, 3.0)))
    """The translational MPC: 4 Hz, H_p 3, H_u 2, NP 50, NC 50, Q^zeta = I, E = I. Deviation: R^zeta =
    diag(1, 3, 3), tilt moves weigh 3, which halves the rate peaks the inner loop makes of tilt steps
    at equal IAE (the measurement: Design notes, docs/design.md)."""
    rotational: SubsystemSettings = field(default_factory=lambda: SubsystemSettings(
        hz=20.0, horizon=5, control_horizon=2, pop_size=20, generations=15))
    """The rotational DE-MPC (``inner_loop="mpc"``): 20 Hz, H_p 5, H_u 2 in rotational periods, NP 20,
    NC 15 (warm started every rotational period; Table 3's 50 / 50 and both rates at 4 Hz are the
    "paper" hierarchy's), Q^eta = R^eta = E = I."""
    strategy: str = "adaptive"
    """DE variant: "adaptive" (ZEPDE-style, the paper's; F and CR are adapted, Table 3 gives none)
    or "rand1bin" with ``de_f``, ``de_cr``."""
    de_f: float = 0.5
    """F of "rand1bin"."""
    de_cr: float = 0.9
    """CR of "rand1bin"."""
    q_velocity: tuple[float, float, float] = (0.3, 0.3, 0.3)
    """Weights [s^2/m^2] on the predicted velocity error to the reference velocity (finite differences
    of the position references). Not in the paper (deviation: without it the 4 Hz hierarchy
    oscillates under the section 7.2 noise; 0 = Table 3's cost)."""
    q_rate: tuple[float, float, float] = (0.02, 0.02, 0.02)
    """Weights [s^2/rad^2] on the predicted Euler-angle rates (reference 0). Not in the paper
    (deviation: damps the attitude loop, -10 % IAE and -25 % rate violations; 0 = off)."""
    tilt_lag: str | None = None
    """Translational model of the rotational loop's lag: the tilt (u_x, u_y) planned for step
    k + j is reached at k + j + 1, and period j sees ``(1 - c1) t_start + c1 u(k+j)``. "delay"
    (c1 = 0): the tilt at its start (period 0 the measured one; the paper hierarchy's, whose 4 Hz
    rotational MPC needs the period); "trapezoid" (1/2): the mean of the tilts at its start and end
    (the fast hierarchy's: its 20 Hz rotational MPC ramps the tilt over the period); "step_response"
    (built-in loop only): c1 is the period mean of that loop's linear step response
    (:func:`tilt_lag_weight`, 0.36 at the default gains and 4 Hz; how each mode compares: Design
    notes, docs/design.md);
    "none" (c1 = 1): the paper's literal model (the tilt acts at once), with which the
    translational loop oscillates (IAE x4 over the built-in loop). None (default): "step_response"
    over the built-in loop, "trapezoid" over a rotational MPC (:attr:`tilt_lag_mode`)."""
    tilt_lag_weight: float | None = None
    """c1 of the tilt lag itself, in [0, 1], over the one ``tilt_lag`` gives (:func:`tilt_lag_weight`);
    None (default): the tilt lag's. What ``quad-formation tune`` searches (a continuous tilt lag)."""
    rho: float = 0.5
    """Input-move penalty factor rho (Table 3)."""
    mu: float = 1.0
    """Weight of the state-limit penalties (Table 3)."""
    lam: float = 1.0
    """lambda, weight of the input-limit penalties (Table 3)."""
    alpha: float = 1.0
    """Weight of the input-move-limit penalties (Table 3)."""
    s_penalty: float = 1.0e5
    """s_i of S(a), eq. (14), where a constraint is violated."""
    sigma: float = 1.0e5
    """Weight of the collision/communication term L(k), eq. (16)."""
    psi_ref_rad: float | None = None
    """Reference yaw psi_r; None: the public config's (pi/6 in the paper)."""
    max_tilt_rad: float = 0.6
    """Largest tilt the translational MPC may command: |(u_x, u_y)| <= sin(max_tilt). Not in the
    paper (Table 2 only bounds |phi|, |theta| by pi/2); a margin below the crash tilt."""
    rate_limit_radps: float | None = None
    """Bound on the predicted Euler-angle rates with ``rate_limits="table2"``; None: Table 2's (1 rad/s)."""
    rate_limits: str = "angles"
    """Rotational state constraints: "angles" (eqs. 12b/15: only phi, theta, psi within Table 2) or
    "table2" (the Euler rates too, S-penalized beyond ``rate_limit_radps``)."""
    inner_loop: str = "builtin"
    """"builtin": the env's attitude loop at the physics rate closes the rotational subsystem (the MPC
    outputs ``[U1, u_x, u_y]``); "mpc": a rotational DE-MPC at ``rotational.hz`` (outputs ``[U1..U4]``)."""
    terminal_scale: float = 0.3
    """Scale of the LQR terminal cost on the last predicted translational error (eq. 33e relaxed,
    :func:`lqr_terminal`); 0: none (the paper's cost, which is knife-edge in q_velocity and rho)."""
    n_substeps: int = 1
    """RK4 steps per control period of the nominal predictor (see ``NominalPredictor``)."""
    warm_start: bool = True
    """Seed the DE with the shifted previous solution (eq. 35) and the held applied input."""
    fallback: str = "hover"
    """What to apply when no candidate satisfies the constraints: "hover", "previous" or "best"."""
    feasibility_tol: float = 1.0e-3
    """Constraint violation (in the constraint's units) still counted as feasible."""
    fused: bool = True
    """Evaluate the nominal model inside the compiled cost kernel (same result, faster)."""


    def __post_init__(self) -> None:
        for sub in SUBSYSTEMS:
            if not isinstance(getattr(self, sub), SubsystemSettings):
                raise ValueError(f"MPCConfig.{sub} must be a SubsystemSettings, got {getattr(self, sub)!r}")
        if self.tilt_lag is not None and self.tilt_lag not in TILT_LAGS:
            raise ValueError(f"MPCConfig.tilt_lag must be None or one of {TILT_LAGS}, got {self.tilt_lag!r}")
        if self.tilt_lag == "step_response" and self.inner_loop != "builtin":
            raise ValueError("MPCConfig.tilt_lag='step_response' models the built-in attitude loop; it needs "
                             f"inner_loop='builtin', got {self.inner_loop!r} (use 'trapezoid' or None)")
        if self.rate_limits not in RATE_LIMITS:
            raise ValueError(f"MPCConfig.rate_limits must be one of {RATE_LIMITS}, got {self.rate_limits!r}")
        if self.inner_loop not in INNER_LOOPS:
            raise ValueError(f"MPCConfig.inner_loop must be one of {INNER_LOOPS}, got {self.inner_loop!r}")
        ratio = self.rotational.hz / self.translational.hz
        if not (ratio >= 1 and abs(ratio - round(ratio)) < 1e-9):
            raise ValueError(f"MPCConfig.rotational.hz must be a multiple of translational.hz="
                             f"{self.translational.hz}, got {self.rotational.hz}")
        if self.tilt_lag_weight is not None and not 0 <= self.tilt_lag_weight <= 1:
            raise ValueError(f"MPCConfig.tilt_lag_weight must be None or in [0, 1], got {self.tilt_lag_weight}")
        if not (math.isfinite(self.terminal_scale) and self.terminal_scale >= 0):
            raise ValueError(f"MPCConfig.terminal_scale must be finite and >= 0, got {self.terminal_scale}")
        if self.fallback not in FALLBACKS:
            raise ValueError(f"MPCConfig.fallback must be one of {FALLBACKS}, got {self.fallback!r}")
        if not 0 < self.max_tilt_rad < math.pi / 2:
            raise ValueError(f"MPCConfig.max_tilt_rad must be in (0, pi/2), got {self.max_tilt_rad}")
        for name in ("rho", "mu", "lam", "alpha", "s_penalty", "sigma", "feasibility_tol"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"MPCConfig.{name} must be finite and >= 0, got {v}")
        for sub in SUBSYSTEMS:
            self.de_config(sub)  # validates NP against the strategy, F, CR

    def subsystem(self, name: str) -> SubsystemSettings:
        """The ``SubsystemSettings`` of ``name`` (``"translational"``, ``"rotational"`` or a ``Subsystem``)."""
        if name not in SUBSYSTEMS:
            raise ValueError(f"unknown subsystem {name!r}; valid: {', '.join(SUBSYSTEMS)}")
        return getattr(self, str(name))

    def de_config(self, subsystem: str = "translational") -> de.DEConfig:
        """The DE settings of a subsystem's MPC: its NP and NC, the shared strategy, F and CR."""
        s = self.subsystem(subsystem)
        return de.DEConfig(pop_size=s.pop_size, generations=s.generations, strategy=self.strategy, f=self.de_f,
                           cr=self.de_cr)

    @property
    def steps_per_period(self) -> int:
        """Env control steps per translational period (1 with the built-in inner loop)."""
        return 1 if self.inner_loop == "builtin" else int(round(self.rotational.hz / self.translational.hz))

    @property
    def env_control_hz(self) -> float:
        """The env's control rate this MPC needs."""
        return self.translational.hz if self.inner_loop == "builtin" else self.rotational.hz

    @property
    def tilt_lag_mode(self) -> str:
        """The tilt lag in force: ``tilt_lag``, or by the inner loop when it is None."""
        if self.tilt_lag is not None:
            return self.tilt_lag
        return "step_response" if self.inner_loop == "builtin" else "trapezoid"


def move_scale(config: PublicConfig, max_tilt_rad: float, translational_dt_s: float | None = None,
               rotational_dt_s: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Default units of the input moves in the R-norm: ``(3,)`` translational and rotational scales.

    Table 3's ``R = I`` does not say in which units; the physical ones (N next to a unitless
    tilt next to N m) make the rotational MPC unable to move (a 10 N m move costs as much as a
    3 rad attitude error). We measure ``U1`` and the torques by the output change they cause
    over one period ``T`` of that subsystem's MPC from rest (ZOH, nominal model; default: the
    env's control period): ``U1``: ``2 m / T^2`` [N per m];
    ``U2, U3``: ``2 I / (l T^2)`` [N m per rad]; ``U4``: ``2 Izz / T^2``; so ``R = I`` weighs such a
    move like a tracking error of the same size. The tilt inputs ``u_x, u_y`` are measured
    relative to their range ``sin(max_tilt)`` (their one-period output effect, ``g T^2 / 2``
    per unit, would make tilt moves nearly free and the attitude reference jumpy; tuned).
    """
    p = config.params
    t2 = (translational_dt_s or config.control_dt_s) ** 2
    r2 = (rotational_dt_s or config.control_dt_s) ** 2
    tilt = math.sin(max_tilt_rad)
    trans = np.array([2 * p.mass_kg / t2, tilt, tilt])
    rot = np.array([2 * p.ixx / (p.arm_m * r2), 2 * p.iyy / (p.arm_m * r2), 2 * p.izz / r2])
    return trans, rot


def limits_pair(low, high) -> np.ndarray:
    """``(2, n)`` C array of lower and upper limits."""
    return np.ascontiguousarray(np.stack([np.asarray(low, float), np.asarray(high, float)]))


def tilt_lag_weight(config: PublicConfig, mpc: MPCConfig, dt_s: float) -> float:
    """``c1`` of ``mpc.tilt_lag_mode`` (``TILT_LAG_WEIGHTS``) for a translational period of ``dt_s`` [s], or
    ``mpc.tilt_lag_weight`` when set.

    ``"step_response"``: the mean over one period of the unit step response, from rest, of the
    built-in attitude loop's roll and pitch PD (``config.attitude_gains``: angular acceleration
    ``kp (r - phi) - kd phi'`` held over each physics step, as the env applies it; linear, i.e.
    below the torque limits), averaged over the two axes: 0.36 at the default gains and 4 Hz.
    With a period start not at rest, or torques at their limits (tilt errors above ~0.12 rad), the
    true mean differs (how little that costs: Design notes, docs/design.md).
    """
    if mpc.tilt_lag_weight is not None:
        return float(mpc.tilt_lag_weight)
    mode = mpc.tilt_lag_mode
    if mode != "step_response":
        return TILT_LAG_WEIGHTS[mode]
    g = config.attitude_gains
    n_sub = max(1, int(round(config.physics_hz * dt_s)))
    h = dt_s / n_sub
    means = []
    for kp, kd in ((g.kp[0], g.kd[0]), (g.kp[1], g.kd[1])):
        angle = rate = area = 0.0
        for _ in range(n_sub):  # exact over a step: the acceleration is held
            acc = kp * (1.0 - angle) - kd * rate
            area += h * angle + h * h / 2 * rate + h ** 3 / 6 * acc
            angle, rate = angle + h * rate + h * h / 2 * acc, rate + h * acc
        means.append(area / dt_s)
    return float(np.mean(means))


def lqr_terminal(config: PublicConfig, mpc: MPCConfig, du_scale: np.ndarray, dt_s: float) -> np.ndarray:
    """``(3, 3)`` per-axis ``(P11, P12, P22)`` of the translational terminal cost (eq. 33e relaxed).

    The paper's stability argument (eqs. 33e-f, 37-39) needs the error to vanish at the end of the
    horizon; we relax that to the infinite-horizon LQR cost-to-go of the final error under the
    MPC's own model and stage cost, per axis: the sampled double integrator ``[e, e_v]`` (period
    ``dt_s``) driven by the acceleration of each period, which the tilt lag makes
    ``(1 - c_1) a(k-1) + c_1 a(k)`` (:func:`tilt_lag_weight`; the thrust axis always ``c_1 = 1``), so
    the state is augmented with the previous acceleration; the stage
    weights ``Q = diag(q, q_velocity)`` and the move penalty ``rho r (a(k) - a(k-1))^2`` in
    acceleration units (``u_x, u_y``: ``g du_scale``; ``U1``: ``du_scale / m``). The kernel takes the
    ``[e, e_v]`` block of that cost-to-go (the pending acceleration at its reference), times
    ``mpc.terminal_scale``.
    """
    from scipy.linalg import solve_discrete_are

    out = np.zeros((3, 3))
    if mpc.terminal_scale == 0:
        return out
    p = config.params
    # translational inputs [U1, u_x, u_y] drive the axes (z, x, y); only the tilts lag
    acc_unit = {0: p.gravity_mps2 * du_scale[1], 1: p.gravity_mps2 * du_scale[2], 2: du_scale[0] / p.mass_kg}
    r_of = {0: mpc.translational.r[1], 1: mpc.translational.r[2], 2: mpc.translational.r[0]}
    weight = tilt_lag_weight(config, mpc, dt_s)
    h = dt_s
    for axis in range(3):
        c1 = weight if axis < 2 else 1.0
        c0 = 1.0 - c1
        a = np.array([[1.0, h, c0 * h * h / 2], [0.0, 1.0, c0 * h], [0.0, 0.0, 0.0]])
        b = np.array([[c1 * h * h / 2], [c1 * h], [1.0]])
        r = mpc.rho * r_of[axis] / acc_unit[axis] ** 2 + 1e-12
        q = np.diag([mpc.translational.q[axis], max(mpc.q_velocity[axis], 1e-9), r])  # r a(k-1)^2 ...
        cross = np.array([[0.0], [0.0], [-r]])  # ... - 2 r a(k) a(k-1) + r a(k)^2: the move
        pm = solve_discrete_are(a, b, q, np.array([[r]]), s=cross)
        out[axis] = mpc.terminal_scale * np.array([pm[0, 0], pm[0, 1], pm[1, 1]])
    return out


HIERARCHIES: dict[str, dict[str, Any]] = {
    "builtin": {"inner_loop": "builtin"},
    "fast": {"inner_loop": "mpc", "rotational.hz": 20.0, "rotational.horizon": 3, "rotational.q": (1.25, 1.25, 1.25)},
    "paper": {"inner_loop": "mpc", "rotational.hz": 4.0, "rotational.horizon": 3, "rotational.control_horizon": 2,
              "rotational.pop_size": 50, "rotational.generations": 50, "rate_limits": "table2", "terminal_scale": 0.0,
              "tilt_lag": "delay", "translational.r": (1.0, 1.0, 1.0)},
}
"""Named hierarchies (module docstring): settings (``MPC_SETTINGS`` names) over the defaults.

"fast": the 20 Hz rotational MPC with H_p 3 and Q^eta = 1.25 I, the least mean IAE on the tuning
seeds with a margin under the 5 % Table 2 violation bound the PID sets are held to (the grid:
Design notes, docs/design.md).

"paper": both MPCs at 4 Hz with the translational MPC's Table 3 budget and horizons (NP = NC = 50,
H_p = 3, H_u = 2) for the rotational one too."""


SUBSYSTEM_FIELDS = tuple(f.name for f in dataclasses.fields(SubsystemSettings))
"""The ``SubsystemSettings`` field names (``translational.<name>``, ``rotational.<name>`` as settings)."""

FLAT_ALIASES: dict[str, str] = {
    "translational_hz": "translational.hz",
    "horizon": "translational.horizon",
    "control_horizon": "translational.control_horizon",
    "pop_size": "translational.pop_size",
    "generations": "translational.generations",
    "q_translational": "translational.q",
    "r_translational": "translational.r",
    "du_scale_translational": "translational.du_scale",
    "du_max_translational": "translational.du_max",
    "compensation_translational": "translational.compensation",
    "rotational_hz": "rotational.hz",
    "rotational_horizon": "rotational.horizon",
    "rotational_control_horizon": "rotational.control_horizon",
    "rotational_pop_size": "rotational.pop_size",
    "rotational_generations": "rotational.generations",
    "q_rotational": "rotational.q",
    "r_rotational": "rotational.r",
    "du_scale_rotational": "rotational.du_scale",
    "du_max_rotational": "rotational.du_max",
    "compensation_rotational": "rotational.compensation",
}
"""The 0.2 names of the subsystem settings (flat ``MPCConfig`` fields then), accepted as aliases of the
dotted names: ``--policy-arg rotational_hz=8`` is ``--policy-arg rotational.hz=8``."""

SHARED_SETTINGS = tuple(f.name for f in dataclasses.fields(MPCConfig))
"""The ``MPCConfig`` field names (``translational`` and ``rotational`` take a whole ``SubsystemSettings``)."""

MPC_SETTINGS = (*SHARED_SETTINGS, *(f"{s}.{f}" for s in SUBSYSTEMS for f in SUBSYSTEM_FIELDS), *FLAT_ALIASES)
"""Every setting name an MPC policy's ``**overrides`` take: the ``MPCConfig`` fields, the dotted subsystem
fields and their 0.2 aliases (``FLAT_ALIASES``)."""


def _checked(overrides: dict[str, Any]) -> dict[str, Any]:
    """``overrides`` by canonical name (aliases replaced by their dotted names), known names only (else
    ``ValueError``, also for a setting given twice under two names); lists, as JSON gives them on the
    command line, become tuples."""
    unknown = sorted(set(overrides) - set(MPC_SETTINGS))
    if unknown:
        raise ValueError(f"unknown MPC setting(s) {unknown}; valid: {sorted(MPC_SETTINGS)}")
    out: dict[str, Any] = {}
    for name, value in overrides.items():
        key = FLAT_ALIASES.get(name, name)
        if key in out:
            names = sorted(n for n in overrides if FLAT_ALIASES.get(n, n) == key)
            raise ValueError(f"MPC setting {key!r} given twice: {names}")
        if key in SUBSYSTEMS and not isinstance(value, SubsystemSettings):
            raise ValueError(f"MPC setting {key!r} takes a SubsystemSettings, got {value!r}; set one field as "
                             f"{key}.<field> ({', '.join(SUBSYSTEM_FIELDS)})")
        out[key] = tuple(value) if isinstance(value, list) else value
    return out


def _merged(low: dict[str, Any], high: dict[str, Any]) -> dict[str, Any]:
    """Canonical settings ``low`` overridden by ``high``; a whole subsystem in ``high`` also overrides
    ``low``'s dotted fields of it."""
    out = {k: v for k, v in low.items() if "." not in k or k.split(".")[0] not in high}
    return {**out, **high}


def _applied(base: MPCConfig, settings: dict[str, Any]) -> MPCConfig:
    """``base`` with canonical ``settings`` (``_checked``): a whole subsystem first, then its dotted fields."""
    if not settings:
        return base
    shared = {k: v for k, v in settings.items() if "." not in k}
    for sub in SUBSYSTEMS:
        fields = {k.split(".", 1)[1]: v for k, v in settings.items() if k.startswith(f"{sub}.")}
        if fields:
            try:
                shared[sub] = dataclasses.replace(shared.get(sub, getattr(base, sub)), **fields)
            except ValueError as e:  # name the subsystem: MPCConfig.rotational.horizon must ...
                raise ValueError(str(e).replace("SubsystemSettings.", f"MPCConfig.{sub}.", 1)) from None
    return dataclasses.replace(base, **shared)


def hierarchy_config(name: str, base: MPCConfig | None = None, **overrides: Any) -> MPCConfig:
    """``MPCConfig`` of the named hierarchy (``HIERARCHIES``) with ``overrides`` (``MPC_SETTINGS`` names)."""
    if name not in HIERARCHIES:
        raise ValueError(f"unknown hierarchy {name!r}; valid: {sorted(HIERARCHIES)}")
    return _applied(base or MPCConfig(), _merged(_checked(HIERARCHIES[name]), _checked(overrides)))


def resolve_settings(mpc_config: MPCConfig | None, hierarchy: str | None, overrides: dict[str, Any],
                     default_hierarchy: str | None = None) -> MPCConfig:
    """``MPCConfig`` from a base config, a hierarchy name (``default_hierarchy`` when neither is
    given) and overrides (``MPC_SETTINGS`` names, checked)."""
    if hierarchy is None and mpc_config is None:
        hierarchy = default_hierarchy
    if hierarchy is not None:
        return hierarchy_config(hierarchy, mpc_config, **overrides)
    return _applied(mpc_config or MPCConfig(), _checked(overrides))


def search_space(mpc: MPCConfig, config: PublicConfig | None = None) -> dict:
    """What ``quad-formation tune`` searches for an MPC with settings ``mpc`` (``agents.search.Param`` by
    label), around its values: the translational Q of x, y and of z, R of the U1 moves and of the tilt
    moves, ``q_velocity`` (every axis), ``terminal_scale`` (0 to 1) and ``tilt_lag_weight`` (c1, 0 to 1;
    shipped: the tilt lag's on ``config``, default the paper scenario's); with a rotational MPC also its
    Q^eta (every angle) and ``q_rate``. Weights x1/3 to x3 on a log scale."""
    from ..search import Param, around, space_dict

    if config is None:
        from quad_formation_env.config import make_config

        config = make_config("paper").public()
    t = mpc.translational
    c1 = tilt_lag_weight(config, mpc, 1.0 / t.hz)
    params = [around("translational.q", t.q[0], 3.0, index=(0, 1), base=t.q),
              around("translational.q", t.q[2], 3.0, index=(2,), base=t.q),
              around("translational.r", t.r[0], 3.0, index=(0,), base=t.r),
              around("translational.r", t.r[1], 3.0, index=(1, 2), base=t.r),
              around("q_velocity", mpc.q_velocity[0], 3.0, index=(0, 1, 2), base=mpc.q_velocity),
              Param("terminal_scale", 0.0, 1.0, shipped=mpc.terminal_scale),
              Param("tilt_lag_weight", 0.0, 1.0, shipped=c1)]
    if mpc.inner_loop == "mpc":
        r = mpc.rotational
        params += [around("rotational.q", r.q[0], 3.0, index=(0, 1, 2), base=r.q),
                   around("q_rate", max(mpc.q_rate[0], 1e-3), 3.0, index=(0, 1, 2), base=mpc.q_rate)]
    return space_dict(params)

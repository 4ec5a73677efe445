"""Typed, frozen configuration and the named scenario presets.

``PublicConfig`` is what a model-based controller may know in advance (nominal
parameters, limits, rates, formation, trajectory); ``EnvConfig`` adds what only
the simulator knows (plant effects, disturbances, reward weights, initial-state
spread). ``make_config(scenario, **overrides)`` builds one; unknown keywords are
rejected with the list of valid ones.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from dataclasses import dataclass, field

import numpy as np

from .formation import FORMATIONS, Formation, paper_square, unreachable_at_start
from .params import AttitudeGains, Disturbance, Limits, PlantEffects, QuadParams
from .trajectories import Helix, Trajectory, make_trajectory


class ActionMode(str, enum.Enum):
    """What an agent commands: ``thrust_torque`` ``[U1..U4]`` or ``translational`` ``[U1, u_x, u_y]``
    (with the built-in attitude loop). ``str``-valued: equal to, and printed / serialized as,
    its plain name (JSON, ``--set action_mode=...``)."""

    THRUST_TORQUE = "thrust_torque"
    TRANSLATIONAL = "translational"

    __str__ = str.__str__
    __format__ = str.__format__
    __repr__ = str.__repr__


ACTION_MODES = tuple(ActionMode)

_KINDS = {
    "float": ("a number", lambda v: isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)),
    "int": ("an int", lambda v: isinstance(v, (int, np.integer)) and not isinstance(v, bool)),
    "bool": ("a bool", lambda v: isinstance(v, (bool, np.bool_))),
    "str": ("a str", lambda v: isinstance(v, str)),
}


def check_field_types(obj) -> None:
    """``TypeError`` naming the field, the expected and the given type for any field of a config
    dataclass whose value has the wrong type (fields annotated float/int/bool/str or a config class)."""
    owner = type(obj).__name__
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        kind = _KINDS.get(f.type)
        if kind is None:
            cls = _CLASSES.get(f.type)
            if cls is not None and not isinstance(v, cls):
                raise TypeError(f"{owner}.{f.name} must be a {cls.__name__}, got {type(v).__name__} {v!r:.60}")
        elif not kind[1](v):
            raise TypeError(f"{owner}.{f.name} must be {kind[0]}, got {type(v).__name__} {v!r:.60}")


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the per-agent reward terms (all rewards are <= 0)."""

    position: float = 1.0
    """Squared position error to the agent's reference [1/m^2]."""
    velocity: float = 0.05
    """Squared velocity error to the reference velocity."""
    attitude: float = 0.5
    """Squared attitude error to the eq. (1) attitude reference [1/rad^2]."""
    action_change: float = 0.01
    """Squared change of the normalized action between control steps."""
    collision: float = 100.0
    """Per neighbour closer than D_safe: weight * (1 + (D_safe - d)^2), eq. (8)."""
    communication: float = 10.0
    """Per graph neighbour farther than D_com: weight * (1 + (d - D_com)^2), eq. (9)."""
    violation: float = 1.0
    """Per state component outside the Table 2 constraints."""
    crash: float = 100.0
    """Once, on the step the agent crashes."""

    def __post_init__(self) -> None:
        check_field_types(self)
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"RewardWeights.{f.name} must be finite and >= 0, got {v}")


@dataclass(frozen=True)
class PublicConfig:
    """What controllers may know: the scenario, nominal model, limits and rates."""

    scenario: str = "paper"
    """Name of the preset this configuration came from."""
    formation: Formation = field(default_factory=paper_square)
    """Offsets, leader, initial positions and communication graph."""
    trajectory: Trajectory = field(default_factory=Helix)
    """The leader's reference path."""
    duration_s: float = 50.0
    """Scenario length; the episode is truncated after it."""
    psi_ref_rad: float = math.pi / 6
    """Reference yaw psi_r."""
    d_safe_m: float = 1.0
    """Anti-collision distance D_safe (eq. 8)."""
    d_com_m: float = 50.0
    """Communication distance D_com (eq. 9)."""
    control_hz: float = 4.0
    """Control rate f_s (the paper's 4 Hz, T = 0.25 s)."""
    physics_hz: float = 100.0
    """RK4 rate; a multiple of control_hz."""
    action_mode: str = "thrust_torque"
    """'thrust_torque' ([U1..U4]) or 'translational' ([U1, u_x, u_y] + built-in attitude loop)."""
    preview_steps: int = 3
    """Reference preview length in observations (H_p)."""
    params: QuadParams = field(default_factory=QuadParams)
    """Nominal model parameters (Table 1)."""
    limits: Limits = field(default_factory=Limits)
    """Input limits and state constraints (Table 2)."""
    attitude_gains: AttitudeGains = field(default_factory=AttitudeGains)
    """Gains of the built-in attitude loop of the translational mode."""

    def __post_init__(self) -> None:
        check_field_types(self)
        if not self.duration_s > 0:
            raise ValueError(f"duration_s must be > 0, got {self.duration_s}")
        if not 0 < self.d_safe_m < self.d_com_m:
            raise ValueError(f"need 0 < d_safe_m < d_com_m, got d_safe_m={self.d_safe_m}, d_com_m={self.d_com_m}")
        if not (self.control_hz > 0 and self.physics_hz >= self.control_hz):
            raise ValueError(f"need 0 < control_hz <= physics_hz, got {self.control_hz}, {self.physics_hz}")
        ratio = self.physics_hz / self.control_hz
        if abs(ratio - round(ratio)) > 1e-9:
            raise ValueError(f"physics_hz must be a multiple of control_hz, got {self.physics_hz} / {self.control_hz}")
        if self.duration_s * self.control_hz < 1 - 1e-9:
            raise ValueError(f"duration_s={self.duration_s} is shorter than one control period "
                             f"({1 / self.control_hz:g} s at control_hz={self.control_hz:g}): 0 steps")
        if self.action_mode not in ACTION_MODES:
            raise ValueError(f"unknown action_mode {self.action_mode!r}; valid: {list(ACTION_MODES)}")
        object.__setattr__(self, "action_mode", ActionMode(self.action_mode))
        if self.preview_steps < 1:
            raise ValueError(f"preview_steps must be >= 1, got {self.preview_steps}")
        if not hasattr(self.trajectory, "evaluate"):
            raise TypeError(f"trajectory must have evaluate(t), got {type(self.trajectory).__name__}")

    @property
    def n_quads(self) -> int:
        return self.formation.n_quads

    @property
    def control_dt_s(self) -> float:
        return 1.0 / self.control_hz

    @property
    def n_substeps(self) -> int:
        """Physics substeps per control period."""
        return int(round(self.physics_hz / self.control_hz))

    @property
    def n_steps(self) -> int:
        """Control steps in one episode (the truncation horizon)."""
        return int(round(self.duration_s * self.control_hz))

    @property
    def agents(self) -> list[str]:
        return [f"quad_{i}" for i in range(self.n_quads)]


@dataclass(frozen=True)
class EnvConfig(PublicConfig):
    """Full simulator configuration; adds what policies may not see."""

    effects: PlantEffects = field(default_factory=PlantEffects.paper)
    """How the plant differs from the nominal model (``PlantEffects()`` = nominal)."""
    disturbance: Disturbance = field(default_factory=Disturbance)
    """White-noise intensities of section 7.2."""
    rewards: RewardWeights = field(default_factory=RewardWeights)
    """Reward term weights."""
    initial_position_std_m: float = 0.1
    """Std of the Gaussian perturbation of the initial positions (seeded)."""
    arena_half_size_m: float = 500.0
    """Leaving the cube |x|, |y|, |z| <= this is a crash."""
    contact_radius_m: float = 0.3
    """Two quads closer than this touch physically."""
    terminate_on_contact: bool = False
    """Whether physical contact is a crash (otherwise only penalized as a collision)."""
    allow_disconnected_start: bool = False
    """Accept a formation whose communication graph, cut at ``d_com_m``, is disconnected at the
    start (otherwise a ``ValueError``: those quads would lose communication from step 1)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if not (self.initial_position_std_m >= 0 and self.arena_half_size_m > 0 and self.contact_radius_m >= 0):
            raise ValueError("need initial_position_std_m >= 0, arena_half_size_m > 0, contact_radius_m >= 0")
        start = self.formation.initial_positions_m
        outside = np.flatnonzero(np.abs(start).max(-1) > self.arena_half_size_m)
        if outside.size:
            raise ValueError(f"quads {[f'quad_{i}' for i in outside.tolist()]} start outside the arena "
                             f"(|x|, |y|, |z| <= arena_half_size_m={self.arena_half_size_m:g} m)")
        if not self.allow_disconnected_start:
            lost = unreachable_at_start(self.formation, self.d_com_m)
            if lost:
                more = f" and {len(lost) - 6} more" if len(lost) > 6 else ""
                shown = ", ".join(f"quad_{i}" for i in lost[:6]) + more
                raise ValueError(
                    f"communication graph is disconnected at the start: {shown} cannot reach the leader "
                    f"quad_{self.formation.leader} over graph links shorter than d_com_m={self.d_com_m:g} m; use a "
                    f"larger d_com_m, a denser topology (e.g. formation.line(n, topology='chain')), "
                    f"or allow_disconnected_start=True")

    def public(self) -> PublicConfig:
        """The read-only part a controller may be given."""
        names = [f.name for f in dataclasses.fields(PublicConfig)]
        return PublicConfig(**{k: getattr(self, k) for k in names})


_CLASSES = {"Formation": Formation, "QuadParams": QuadParams, "Limits": Limits, "AttitudeGains": AttitudeGains,
            "PlantEffects": PlantEffects, "Disturbance": Disturbance, "RewardWeights": RewardWeights}


def _tracking(**_: object) -> dict:
    start = Helix().evaluate(0.0)[0]
    return {"formation": Formation(np.zeros((1, 3)), start[None, :], 0, np.zeros((1, 1), bool), "single")}


SCENARIOS: dict[str, dict] = {
    "paper": {},
    "paper_nominal": {"effects": PlantEffects()},
    "tracking": {"builder": _tracking},
    "figure_eight": {"trajectory": "figure_eight", "formation": "paper_square"},
    "waypoints": {"trajectory": "waypoints", "formation": "paper_square"},
    "line": {"formation": "line"},
    "v": {"formation": "v"},
    "grid": {"formation": "grid"},
}
"""Named presets. Each is the paper setup with some fields changed."""


ANY_N_SCENARIOS = tuple(k for k, v in SCENARIOS.items() if v.get("formation") in FORMATIONS
                        and v["formation"] != "paper_square")
"""Scenarios whose formation family takes any ``n_quads`` (the others have a fixed formation)."""


def config_keywords() -> list[str]:
    """Every keyword ``make_config`` (and so ``parallel_env``) accepts besides the scenario."""
    return sorted({f.name for f in dataclasses.fields(EnvConfig) if f.name != "scenario"} | {"n_quads"})


def unexpected_keywords(names, valid) -> TypeError:
    """The ``TypeError`` Python raises for unknown keywords, with the valid names listed."""
    names = sorted(names)
    quoted = ", ".join(repr(n) for n in names)
    plural = "s" if len(names) > 1 else ""
    return TypeError(f"unexpected keyword argument{plural} {quoted}; valid: {', '.join(sorted(valid))}")


def make_config(scenario: str = "paper", **overrides) -> EnvConfig:
    """Build an ``EnvConfig`` from a preset name and keyword overrides.

    Besides every ``EnvConfig`` field, two convenience keywords are accepted:
    ``n_quads`` (with a scenario of ``ANY_N_SCENARIOS`` or a formation name) and
    ``formation`` / ``trajectory`` given by name (``"v"``, ``"figure_eight"``...).
    Formations built by name start in formation around the trajectory's start point.
    ``n_quads`` never changes a fixed formation: ``make_config("paper", n_quads=6)`` is a
    ``ValueError`` naming the scenarios that take any N. Unknown keywords raise ``TypeError``,
    values of the wrong type ``TypeError``, invalid values ``ValueError``.
    """
    if not isinstance(scenario, str):
        raise TypeError(f"scenario must be a str, got {type(scenario).__name__} {scenario!r:.60}")
    if scenario not in SCENARIOS:
        raise ValueError(f"unknown scenario {scenario!r}; valid: {sorted(SCENARIOS)}")
    valid = config_keywords()
    unknown = set(overrides) - set(valid)
    if unknown:
        raise unexpected_keywords(unknown, valid)
    n_quads = overrides.get("n_quads")
    if n_quads is not None:
        if not isinstance(n_quads, (int, np.integer)) or isinstance(n_quads, bool):
            raise TypeError(f"n_quads must be an int, got {type(n_quads).__name__} {n_quads!r:.60}")
        if n_quads < 1:
            raise ValueError(f"n_quads must be >= 1, got {n_quads}")
    preset = dict(SCENARIOS[scenario])
    builder = preset.pop("builder", None)
    fields_ = {**preset, **(builder() if builder else {}), **overrides, "scenario": scenario}
    fields_.pop("n_quads", None)
    if isinstance(fields_.get("trajectory"), str):
        fields_["trajectory"] = make_trajectory(fields_["trajectory"])
    trajectory = fields_.get("trajectory", Helix())
    formation = fields_.get("formation")
    explicit = "formation" in overrides
    if isinstance(formation, str):
        if formation not in FORMATIONS:
            raise ValueError(f"unknown formation {formation!r}; valid: {sorted(FORMATIONS)}")
        fixed = formation == "paper_square" and not explicit
        if fixed and n_quads not in (None, 5):
            raise _fixed_formation(scenario, 5, n_quads)
        start = np.asarray(trajectory.evaluate(0.0)[0], dtype=float)
        fields_["formation"] = FORMATIONS[formation](5 if n_quads is None else int(n_quads), start_m=start)
    elif n_quads is not None:
        count = paper_square().n_quads if formation is None else getattr(formation, "n_quads", None)
        if count is not None and count != n_quads:
            if explicit:
                raise ValueError(f"n_quads={n_quads} disagrees with the given formation's {count} quads")
            raise _fixed_formation(scenario, count, n_quads)
    return EnvConfig(**fields_)


def _fixed_formation(scenario: str, count: int, n_quads: int) -> ValueError:
    return ValueError(f"scenario {scenario!r} has a fixed {count}-quad formation, so n_quads={n_quads} would change "
                      f"it; scenarios that take any N: {', '.join(ANY_N_SCENARIOS)} (or pass formation='line', 'v' "
                      f"or 'grid')")

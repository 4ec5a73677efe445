"""The preset table, and policy specs: everything a policy name may be.

A **preset** is a named configuration of one controller family: ``register(name, entry_point,
kwargs, label=..., summary=...)`` in the style of ``gymnasium.register``. The table below is the
only list of the shipped controllers: tables, ``quad-formation policies``, the docs and the
regression recordings derive from it. Names follow one scheme, ``family`` or
``family/hierarchy``: the bare family flies over the env's built-in attitude loop (4 Hz outer
loop, attitude PD at the physics rate); ``/fast`` puts the family's own attitude controller at
20 Hz under the 4 Hz outer loop; ``/paper`` is the paper's literal hierarchy, both loops at 4 Hz.

A **policy spec** (``resolve(spec)``) is one of

- a preset name (``"mpc/fast"``); a deprecated name of an earlier version (``DEPRECATED``) still
  resolves, with one warning per process;
- ``"package.module:attribute"``: a ``Policy`` class or a factory ``(public_config, **kwargs) ->
  Policy`` (an ``env_overrides(**kwargs)`` attribute declares the env it needs);
- the name of an entry point in the group ``quad_formation.policies`` (a third-party package
  declares ``[project.entry-points."quad_formation.policies"] mine = "pkg.mod:MyPolicy"``);
- ``"sb3:PATH.zip"``: a stable-baselines3 model (PPO, A2C, SAC, TD3) trained on the project's
  Gymnasium ids or its swarm adapter (``agents.sb3_zip.SB3ZipPolicy``);
- ``"run:PATH"`` or the folder ``PATH`` itself: a finished run of ``quad-formation train-rl`` /
  ``rl-benchmark`` (its ``run.json`` names the weights, loaded by ``agents.rl.RLPolicy``).
- ``"tuned:PATH.json"`` or ``"PATH.json"``: a tuned preset written by ``quad-formation tune``, its base
  preset with the tuned keywords (``TUNED_FORMAT``).

The resolved ``PolicySpec`` is frozen and picklable: it carries the spec text and keywords, and
workers import what it names themselves.
"""

from __future__ import annotations

import dataclasses
import importlib
import importlib.metadata
import json
import re
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

ENTRY_POINT_GROUP = "quad_formation.policies"
SB3_PREFIX = "sb3:"
RUN_PREFIX = "run:"
RUN_POLICY = "agents.lab.rl_algorithms:RunPolicy"
"""What a training run folder resolves to (``run:PATH``, or a folder with a ``run.json``)."""
TUNED_PREFIX = "tuned:"
TUNED_FORMAT = "quad-formation-tuned/1"
"""The format of a tuned preset file (``quad-formation tune``): ``{"format", "base", "kwargs", ...}``."""
_NAME = re.compile(r"^[a-z][a-z0-9_]*(/[a-z0-9][a-z0-9_-]*)?$")


@dataclass(frozen=True)
class Preset:
    """One row of the preset table: ``entry_point`` (``"module:attr"``) called with ``kwargs``."""

    name: str
    entry_point: str
    kwargs: Mapping[str, Any]
    label: str
    """Display name in tables and figures."""
    summary: str
    """One line: what it is."""
    requires: tuple[str, ...] = ()
    """Importable modules it needs beyond the default install."""
    harness_only: bool = False
    """A reference row that the harness builds with the plant (never a shipped controller)."""
    tuned: bool = False
    """In the tuning protocol (the comparison tables' controllers)."""
    tuning: Tuning | None = None
    """How the protocol chose its settings (``TUNED_DIR``); None: not in it, or its study not run yet."""


@dataclass(frozen=True)
class Tuning:
    """The tuning protocol's record of one preset (``quad-formation tune``, file ``TUNED_DIR/<stem>.json``).

    The protocol gives every preset of the comparison tables the same trial budget on the same tuning
    seeds; its best trial is adopted when it beats the settings the preset had before (``value <
    shipped_value``, mean IAE over the tuning seeds with Table 2 violations under 5 %), else they are kept."""

    trials: int
    seeds: tuple[int, ...]
    value: float
    """Mean IAE of the best trial on the tuning seeds."""
    shipped_value: float
    """Mean IAE of the settings before tuning, on the same seeds (trial 0 of the study)."""
    adopted: bool
    kwargs: Mapping[str, Any]
    """The tuned constructor keywords (applied only when ``adopted``)."""
    command: str
    train_steps: int = 0
    """A trained family (PPO): agent-steps each trial trained for; 0 for the others."""
    full_budget: Mapping[str, Any] | None = None
    """A trained family's decision (``scripts/retrain_tuned.py``): the best trial's hyperparameters retrained on
    the preset's full budget and flown on the tuning seeds next to the shipped policy (``steps``, ``value``,
    ``shipped_value``, ``adopted``). Adopted weights replace the preset's shipped ones, so no keyword applies."""

    @classmethod
    def load(cls, path: Path) -> Tuning:
        """Read a tuned-preset file (``TUNED_FORMAT``); ``ValueError`` when it is not one."""
        data = json.loads(path.read_text())
        if data.get("format") != TUNED_FORMAT:
            raise ValueError(f"{path} is not a tuned preset (format {TUNED_FORMAT!r})")
        full = data.get("full_budget")
        train_steps = int(data.get("training", {}).get("steps", 0))
        if train_steps or full is not None:  # a reduced-budget trial's weights are never a preset's
            adopted, kwargs = bool(full and full["adopted"]), {}
        else:
            adopted, kwargs = data["trial"] != 0 and data["value"] < data["shipped_value"], dict(data["kwargs"])
        return cls(int(data["complete_trials"]), tuple(data["seeds"]), float(data["value"]),
                   float(data["shipped_value"]), adopted, MappingProxyType(kwargs), data["command"], train_steps,
                   MappingProxyType(dict(full)) if full is not None else None)

    def line(self) -> str:
        """One line for the tables, e.g. ``tuned, 20 trials on seeds 100-119: IAE 1.082 -> 1.060``."""
        seeds = f"{self.seeds[0]}-{self.seeds[-1]}" if list(self.seeds) == list(
            range(self.seeds[0], self.seeds[-1] + 1)) else ",".join(map(str, self.seeds))
        head = f"{self.trials} trials on seeds {seeds}"
        if self.train_steps:
            head = f"{self.trials} trials of {self.train_steps:,} agent-steps on seeds {seeds}"
            study = f"IAE {self.shipped_value:.4g} -> {self.value:.4g}" if self.value < self.shipped_value else \
                f"no trial beat its IAE {self.shipped_value:.4g}"
            full = self.full_budget
            if full is None:
                return f"kept, {head}: {study}; the best trial not yet retrained on the full budget"
            retrained = (f"retrained on {int(full['steps']):,} agent-steps: IAE {full['shipped_value']:.4g} -> "
                         f"{full['value']:.4g}")
            return f"{'tuned' if self.adopted else 'kept'}, {head}: {study}; {retrained}" + (
                "" if self.adopted else " (not better: the shipped policy kept)")
        if self.adopted:
            return f"tuned, {head}: IAE {self.shipped_value:.4g} -> {self.value:.4g}"
        return f"kept, {head}: no trial beat its IAE {self.shipped_value:.4g}"


def file_stem(name: str) -> str:
    """A policy name as a file-name part: ``/`` -> ``+``, every other character but letters, digits, ``_``
    and ``-`` -> ``_`` (``mpc/fast`` -> ``mpc+fast``); results files are ``<policy>@<scenario>...``, and
    neither part contains ``@``."""
    return "".join(c if c.isalnum() or c in "-_+" else "_" for c in name.replace("/", "+"))


TUNED_DIR = Path(__file__).resolve().parent / "tuned"
"""The tuning protocol's results, one tuned-preset file per preset (``<file_stem>.json``)."""

PRESETS: dict[str, Preset] = {}
"""Every preset, in registration order."""


def register(name: str, entry_point: str, kwargs: Mapping[str, Any] | None = None, *, label: str, summary: str,
             requires: tuple[str, ...] = (), harness_only: bool = False, tuned: bool = False) -> Preset:
    """Add a preset to ``PRESETS`` (``ValueError`` for a bad or taken name or entry point).

    ``tuned``: the preset is in the tuning protocol; its record ``TUNED_DIR/<file_stem(name)>.json``, when
    there, is read now and its keywords applied over ``kwargs`` where the protocol adopted them."""
    if not _NAME.match(name):
        raise ValueError(f"preset name {name!r} must be 'family' or 'family/variant' (lower case, digits, _ and -)")
    if name in PRESETS or name in DEPRECATED:
        raise ValueError(f"preset {name!r} is already registered")
    if entry_point.count(":") != 1:
        raise ValueError(f"entry point {entry_point!r} must be 'package.module:attribute'")
    record = TUNED_DIR / f"{file_stem(name)}.json"
    tuning = Tuning.load(record) if tuned and record.is_file() else None
    kwargs = {**(kwargs or {}), **(tuning.kwargs if tuning is not None and tuning.adopted else {})}
    PRESETS[name] = Preset(name, entry_point, MappingProxyType(kwargs), label, summary, tuple(requires),
                           harness_only, tuned, tuning)
    return PRESETS[name]


DEPRECATED: dict[str, str] = {
    "pid_translational": "pid",
    "pid_fast": "pid/fast",
    "pid_rate_limited": "pid/fast-rate-limited",
    "mpc_fast": "mpc/fast",
    "mpc_fast_rate_limited": "mpc/fast-rate-limited",
    "mpc_paper": "mpc/paper",
    "rnn_mpc_fast": "rnn_mpc/fast",
    "rnn_mpc_paper": "rnn_mpc/paper",
    "oracle_mpc": "mpc/oracle",
    "rnn_mpc_identified": "rnn_mpc/identified",
}
"""Names of version 0.x -> their preset; they resolve with a warning until the next minor version.
``pid`` itself changed meaning: it was the 4 Hz cascaded PID, now ``pid/paper``."""

_PID, _MPC, _RL = "agents.pid:CascadedPID", "agents.mpc:HierarchicalMPC", "agents.rl:RLPolicy"
_RATE_LIMITED = {"rate_limits": "table2"}

register("pid", _PID, {"hierarchy": "builtin"}, label="PID",
         summary="position PID over the env's built-in attitude loop", tuned=True)
register("pid/fast", _PID, {"hierarchy": "fast"}, label="PID (20 Hz attitude)",
         summary="position PID 4 Hz over its own attitude PID at 20 Hz", tuned=True)
register("pid/fast-rate-limited", _PID, {"hierarchy": "fast", "gains": "fast_rate_limited"},
         label="PID (20 Hz attitude, rate-limited)",
         summary="pid/fast with the rate setpoint clamped to Table 2's 1 rad/s")
register("pid/paper", _PID, {"hierarchy": "paper"}, label="PID (both 4 Hz)",
         summary="cascaded PID, both loops at the paper's 4 Hz")
register("mpc", _MPC, {"hierarchy": "builtin"}, label="MPC (nominal model)",
         summary="translational DE-MPC (nominal model) over the env's built-in attitude loop", tuned=True)
register("mpc/fast", _MPC, {"hierarchy": "fast"}, label="MPC (20 Hz rotational MPC)",
         summary="translational DE-MPC 4 Hz over a rotational DE-MPC at 20 Hz (nominal model)", tuned=True)
register("mpc/fast-rate-limited", _MPC, {"hierarchy": "fast", **_RATE_LIMITED},
         label="MPC (20 Hz rotational MPC, Table 2 rates)",
         summary="mpc/fast whose rotational MPC also penalizes Euler rates beyond Table 2")
register("mpc/paper", _MPC, {"hierarchy": "paper"}, label="MPC (paper: both 4 Hz)",
         summary="the paper's literal hierarchy: both DE-MPCs at 4 Hz (nominal model)")
register("rnn_mpc", _MPC, {"hierarchy": "builtin", "predictor": "rnn"}, label="RNN-DE-MPC",
         summary="translational RNN-DE-MPC (shipped RNN) over the env's built-in attitude loop", tuned=True)
register("rnn_mpc/fast", _MPC, {"hierarchy": "fast", "predictor": "rnn"}, label="RNN-DE-MPC (20 Hz rotational MPC)",
         summary="RNN-DE-MPC 4 Hz over a rotational RNN-DE-MPC at 20 Hz", tuned=True)
register("rnn_mpc/paper", _MPC, {"hierarchy": "paper", "predictor": "rnn"}, label="RNN-DE-MPC (paper: both 4 Hz)",
         summary="the paper's RNN-DE-MPC: both loops at 4 Hz")


def _settings_of(name: str) -> dict[str, Any]:
    """A preset's keywords without its predictor: a reference row flies the settings of the controller it is
    the reference for, so that only the model or the solver differs."""
    return {k: v for k, v in PRESETS[name].kwargs.items() if k != "predictor"}


register("ppo", _RL, {}, label="PPO", summary="the shipped SB3 PPO policy, shared by all quads, over the built-in loop",
         tuned=True)
register("mpc/oracle", "agents.lab.oracle:OracleMPC", _settings_of("rnn_mpc"), harness_only=True,
         label="oracle MPC (true plant + mean wind; reference, harness only)",
         summary="the MPC with the plant's true model and rnn_mpc's settings: what a perfect learned model could "
                 "reach")
register("rnn_mpc/identified", "agents.lab.identified:IdentifiedRNNMPC", _settings_of("rnn_mpc"), harness_only=True,
         label="RNN-DE-MPC identified on this plant (reference, harness only)",
         summary="the shipped identification recipe run on the episode's own plant, then RNN-DE-MPC")
register("mpc/exact", "agents.mpc.reference:ExactMPC", _settings_of("mpc"), harness_only=True,
         requires=("casadi",), label="MPC, exact solver (DE + IPOPT multi-start; reference, harness only)",
         summary="mpc with each DE solve followed by CasADi/IPOPT from several starts, best by the same cost")
register("mpc/fast-exact", "agents.mpc.reference:ExactMPC", _settings_of("mpc/fast"), harness_only=True,
         requires=("casadi",), label="MPC (20 Hz rotational MPC), exact solver (reference, harness only)",
         summary="mpc/fast with both DE-MPCs' solves followed by CasADi/IPOPT multi-start")


def _load_object(entry_point: str) -> Any:
    module, _, attr = entry_point.partition(":")
    obj = importlib.import_module(module)
    for part in attr.split("."):
        obj = getattr(obj, part)
    return obj


def _entry_points() -> dict[str, str]:
    return {ep.name: ep.value for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)}


class PolicySpecError(ValueError):
    """A policy spec that names nothing loadable; the message is one line."""


@dataclass(frozen=True)
class PolicySpec:
    """A resolved policy spec (see the module docstring): what to build, picklable.

    ``kind``: ``"preset"``, ``"object"`` (module:attr or an entry point) or ``"sb3"``; ``target``:
    the entry point, or the zip's absolute path; ``kwargs``: the preset's keywords updated by the
    caller's."""

    name: str
    kind: str
    target: str
    kwargs: Mapping[str, Any] = field(default_factory=dict)
    label: str = ""
    harness_only: bool = False
    obj: Any = field(default=None, compare=False, repr=False)
    """The class or factory itself when given as an object (a lambda does not pickle: serial only)."""

    @property
    def id(self) -> str:
        """What identifies the policy in stored settings: the preset name, ``module:attr`` or ``sb3:<abs path>``."""
        return {"preset": self.name, "object": self.target, "sb3": f"{SB3_PREFIX}{self.target}"}[self.kind]

    def with_kwargs(self, **kwargs: Any) -> PolicySpec:
        """The same spec with more constructor keywords."""
        return dataclasses.replace(self, kwargs={**self.kwargs, **kwargs})

    def resolved(self) -> PolicySpec:
        """The spec with its keywords in the factory's canonical, validated form (``resolve_kwargs``,
        e.g. the MPC's settings as one ``MPCConfig``): resolved here once, not again per episode."""
        canon = getattr(self.factory(), "resolve_kwargs", None)
        return self if canon is None else dataclasses.replace(self, kwargs=dict(canon(**self.kwargs)))

    def factory(self) -> Callable[..., Any]:
        """The class or factory ``(public_config, **kwargs) -> Policy`` (imported now; ``ImportError`` or
        ``AttributeError`` when its module or attribute is not there)."""
        if self.obj is not None:
            return self.obj
        if self.kind == "sb3":
            from .sb3_zip import SB3ZipPolicy

            return SB3ZipPolicy.from_zip(self.target)
        return _load_object(self.target)  # ImportError / AttributeError: a module that is not there

    def env_overrides(self, **kwargs: Any) -> dict[str, Any]:
        """The env fields this policy (with more constructor ``kwargs``) needs: its factory's
        ``env_overrides``."""
        need = getattr(self.factory(), "env_overrides", None)
        return dict(need(**{**self.kwargs, **kwargs})) if need is not None else {}

    def loops(self, **kwargs: Any) -> str:
        """One line of its loops and rates (its factory's ``loops``)."""
        loops = getattr(self.factory(), "loops", None)
        return loops(**{**self.kwargs, **kwargs}) if loops is not None else "user policy (loops not declared)"

    def preset(self) -> Preset | None:
        """The preset this spec names (None for a module, an entry point, a zip or a tuned file)."""
        preset = PRESETS.get(self.name) if self.kind == "preset" else None
        return preset if preset is not None and preset.entry_point == self.target else None

    def tuning(self) -> Tuning | None:
        """The tuning protocol's record of the preset this spec names (None for anything else)."""
        preset = self.preset()
        return preset.tuning if preset is not None else None

    def __call__(self, public_config, **kwargs: Any):
        """``build`` with more constructor ``kwargs``: a spec acts like the policy class it names."""
        return self.with_kwargs(**kwargs).build(public_config)

    def build(self, public_config, plant=None):
        """The policy for an env's ``public_config``; a harness-only reference also gets ``plant``
        (the env's full ``EnvConfig``)."""
        factory = self.factory()
        kwargs = dict(self.kwargs)
        if getattr(factory, "harness_plant", False):
            kwargs["plant"] = plant
        return factory(public_config, **kwargs)

    def file_stem(self) -> str:
        """This spec's name as a file-name part (``file_stem``)."""
        return file_stem(self.name)


_WARNED: set[str] = set()


def resolve(spec: Any, **kwargs: Any) -> PolicySpec:
    """The ``PolicySpec`` of ``spec`` (a ``PolicySpec``, a spec string, a policy class or factory
    object) with constructor ``kwargs``; ``PolicySpecError`` (one line) when it names nothing."""
    if isinstance(spec, PolicySpec):
        return spec.with_kwargs(**kwargs) if kwargs else spec
    if not isinstance(spec, str):
        if not callable(spec):
            raise PolicySpecError(f"a policy is a spec string, a Policy class or a factory, got {spec!r}")
        target = f"{spec.__module__}:{getattr(spec, '__qualname__', type(spec).__qualname__)}"
        name = getattr(spec, "name", None) if isinstance(getattr(spec, "name", None), str) else None
        name = name or getattr(spec, "__name__", type(spec).__name__)
        return PolicySpec(name, "object", target, dict(kwargs), name, obj=spec)
    text = spec.strip()
    if text in DEPRECATED:
        new = DEPRECATED[text]
        if text not in _WARNED:
            _WARNED.add(text)
            warnings.warn(f"policy name {text!r} is deprecated and goes in the next minor version; use {new!r}",
                          FutureWarning, stacklevel=2)
        text = new
    if text in PRESETS:
        p = PRESETS[text]
        return PolicySpec(p.name, "preset", p.entry_point, {**p.kwargs, **kwargs}, p.label,
                          p.harness_only)
    if text.startswith(TUNED_PREFIX) or (text.endswith(".json") and Path(text).expanduser().is_file()):
        return _tuned(text, kwargs)
    if text.startswith(RUN_PREFIX) or (Path(text).expanduser() / "run.json").is_file():
        return _run_spec(text, kwargs)
    if text.startswith(SB3_PREFIX):
        path = Path(text[len(SB3_PREFIX):]).expanduser()
        if path.suffix != ".zip" or not path.is_file():
            raise PolicySpecError(f"{text}: no stable-baselines3 model zip at {path}")
        return PolicySpec(text, "sb3", str(path.resolve()), dict(kwargs), f"SB3 {path.name}")
    points = _entry_points()
    if text in points:
        return PolicySpec(text, "object", points[text], dict(kwargs), text)
    if ":" in text:
        out = PolicySpec(text, "object", text, dict(kwargs), text)
        try:
            out.factory()  # fails here, with the reason, rather than in a worker
        except (ImportError, AttributeError) as e:
            raise PolicySpecError(f"policy {text!r} cannot be loaded: {type(e).__name__}: {e}") from None
        return out
    installed = f", or an installed entry point ({', '.join(points)})" if points else ""
    raise PolicySpecError(f"unknown policy {text!r}; valid: {', '.join(PRESETS)}, 'package.module:attr', "
                          f"'sb3:PATH.zip', 'run:PATH'{installed}")


def _tuned(text: str, kwargs: dict[str, Any]) -> PolicySpec:
    """A tuned preset file (``quad-formation tune``): its base preset with the file's keywords, then ``kwargs``;
    named ``tuned:<file stem>``."""
    import json

    path = Path(text[len(TUNED_PREFIX):] if text.startswith(TUNED_PREFIX) else text).expanduser()
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise PolicySpecError(f"{text}: no readable tuned-preset JSON file at {path} ({type(e).__name__})") from None
    if not isinstance(data, dict) or data.get("format") != TUNED_FORMAT or not isinstance(data.get("kwargs"), dict):
        raise PolicySpecError(f"{text}: {path} is not a tuned preset (format {TUNED_FORMAT!r})")
    base = data.get("base")
    if base not in PRESETS:
        raise PolicySpecError(f"{text}: its base {base!r} is not a preset; valid: {', '.join(PRESETS)}")
    p = PRESETS[base]
    return PolicySpec(f"tuned:{path.stem}", "preset", p.entry_point, {**p.kwargs, **data["kwargs"], **kwargs},
                      f"{p.label}, tuned ({path.name})", p.harness_only)


def _run_spec(text: str, kwargs: dict[str, Any]) -> PolicySpec:
    """The spec of a training run folder (``run:PATH`` or the folder): its finished weights, pinned by
    their SHA-256, through ``agents.lab.rl_algorithms:RunPolicy``."""
    import json

    path = Path(text[len(RUN_PREFIX):] if text.startswith(RUN_PREFIX) else text).expanduser()
    try:
        run = json.loads((path / "run.json").read_text())
        meta = json.loads((path / f"{run['weights']}.json").read_text()) if run.get("status") == "done" else None
    except (OSError, ValueError, KeyError, TypeError):
        raise PolicySpecError(f"{text}: no finished training run in {path} (run.json and its weights)") from None
    if meta is None:
        raise PolicySpecError(f"{text}: the run in {path} has not finished (status {run.get('status')!r})")
    return PolicySpec(text, "object", RUN_POLICY, {"run": str(path.resolve()), "sha256": meta.get("sha256"),
                                                   **kwargs}, f"{run.get('algo', 'RL')} {path.name}")


def policy_class(spec: Any) -> Any:
    """The class or factory a policy spec names."""
    return resolve(spec).factory()


def make_policy(spec: Any, config, **kwargs: Any):
    """The policy of a spec (a preset name, ``module:attr``, ``sb3:PATH.zip``...) for an env's
    ``public_config``, with constructor ``kwargs`` over the preset's."""
    return resolve(spec, **kwargs).build(config)


def env_config(policy: Any, scenario: str = "paper", **overrides: Any):
    """The ``EnvConfig`` of ``scenario`` with ``overrides`` and what ``policy`` (a spec or
    ``PolicySpec``) needs; ``ValueError`` for an unknown scenario or an override that contradicts
    the policy's needs."""
    return config_with_needs(scenario, overrides, resolve(policy).env_overrides())


def config_with_needs(scenario: str, overrides: Mapping[str, Any], needs: Mapping[str, Any]):
    """``make_config(scenario, **overrides, **needs)``; ``ValueError`` for an unknown scenario or an
    override that contradicts a need."""
    from quad_formation_env.config import SCENARIOS, make_config

    if scenario not in SCENARIOS:
        raise ValueError(f"unknown scenario {scenario!r}; valid: {sorted(SCENARIOS)}")
    clash = {k for k in set(overrides) & set(needs) if overrides[k] != needs[k]}
    if clash:
        raise ValueError(f"overrides {sorted(clash)} conflict with what the policy needs: "
                         f"{ {k: needs[k] for k in sorted(clash)} }")
    return make_config(scenario, **{**overrides, **needs})


def make_env(policy: Any, scenario: str = "paper", **overrides: Any):
    """The PettingZoo env of ``scenario`` configured for ``policy`` (a spec: ``"mpc/fast"``,
    ``"pkg.mod:MyPolicy"``, ``"sb3:model.zip"``...), with ``make_config`` ``overrides``.

    Example: ``env = agents.make_env("mpc/fast"); policy = agents.make_policy("mpc/fast",
    env.public_config)``."""
    from quad_formation_env.parallel_env import QuadFormationParallelEnv

    return QuadFormationParallelEnv(config=env_config(policy, scenario, **overrides))


def public_presets() -> list[Preset]:
    """The shipped controllers (no harness-only references), in table order."""
    return [p for p in PRESETS.values() if not p.harness_only]


__all__ = ["DEPRECATED", "ENTRY_POINT_GROUP", "PRESETS", "TUNED_FORMAT", "PolicySpec", "PolicySpecError", "Preset",
           "config_with_needs", "env_config", "file_stem", "make_env", "make_policy", "policy_class", "public_presets",
           "register", "resolve"]

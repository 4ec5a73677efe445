"""Search spaces of the controller families: ``Param``, one tunable setting with its range.

A family declares its own space as a classmethod ``search_space(**preset_kwargs) -> dict[str, Param]``
(``CascadedPID``, ``HierarchicalMPC``), keyed by ``Param.label``, with ranges around the values the
preset ships; ``quad-formation tune`` (``agents.lab.tuning``) samples it and never names a setting
itself. ``Param.name`` is a keyword the family's constructor takes (a PID gain ``position.kp``, an MPC
setting ``translational.q``); a vector setting is tuned per group of entries (``index``), the other
entries keeping the preset's values (``base``). ``space_kwargs(space, values)`` turns sampled values
into constructor keywords, ``shipped_values(space)`` gives the preset's own point.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

PARAM_TYPES = ("float", "int")


@dataclass(frozen=True)
class Param:
    """One tunable setting: ``name`` (the constructor keyword it sets), the range ``[low, high]``, sampled
    on a log scale (``log``, needs ``low > 0``) or uniformly, as a ``type`` ``"float"`` or ``"int"``.

    ``index``: the entries of a vector setting this value sets (e.g. ``(0, 1)``: x and y); ``None``: the
    whole setting (a scalar, or a vector the family broadcasts). ``base``: the preset's whole value of a
    vector setting (its other entries stay so). ``shipped``: the preset's value of this parameter."""

    name: str
    low: float
    high: float
    log: bool = False
    type: str = "float"
    index: tuple[int, ...] | None = None
    base: tuple[float, ...] | None = None
    shipped: float | None = None

    def __post_init__(self) -> None:
        if self.index is not None:
            object.__setattr__(self, "index", tuple(int(i) for i in self.index))
        if self.base is not None:
            object.__setattr__(self, "base", tuple(float(b) for b in self.base))
        self.check()

    @property
    def label(self) -> str:
        """``name`` or ``name[i,j]`` (the parameter's name in the study)."""
        return self.name if self.index is None else f"{self.name}[{','.join(map(str, self.index))}]"

    def check(self) -> None:
        """``ValueError`` (one line) for an empty, inverted or non-finite range, a log range reaching 0, an
        unknown type or an index without its base."""
        if self.type not in PARAM_TYPES:
            raise ValueError(f"parameter {self.label}: type must be one of {PARAM_TYPES}, got {self.type!r}")
        if not (isinstance(self.low, (int, float)) and isinstance(self.high, (int, float))
                and math.isfinite(self.low) and math.isfinite(self.high)):
            raise ValueError(f"parameter {self.label}: the range must be two finite numbers, got "
                             f"{self.low!r}:{self.high!r}")
        if not self.low < self.high:
            what = "empty" if self.low == self.high else "inverted"
            raise ValueError(f"parameter {self.label}: {what} range {self.low:g}:{self.high:g}; need LOW < HIGH")
        if self.log and self.low <= 0:
            raise ValueError(f"parameter {self.label}: a log range needs LOW > 0, got {self.low:g}")
        if self.type == "int" and math.ceil(self.low) > math.floor(self.high):
            raise ValueError(f"parameter {self.label}: no integer in {self.low:g}:{self.high:g}")
        if self.index is not None:
            if self.base is None or not self.index or any(not 0 <= i < len(self.base) for i in self.index):
                raise ValueError(f"parameter {self.label}: index {self.index} needs the whole value (base) it "
                                 f"indexes, got {self.base}")

    def with_range(self, low: float, high: float, log: bool | None = None) -> Param:
        """The same parameter over another range (``shipped`` dropped when outside it)."""
        shipped = self.shipped if self.shipped is not None and low <= self.shipped <= high else None
        return Param(self.name, low, high, self.log if log is None else log, self.type, self.index, self.base,
                     shipped)

    def to_dict(self) -> dict[str, Any]:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Param:
        """A ``Param`` from ``to_dict``'s form (``ValueError`` for unknown or missing keys)."""
        fields = {"name", "low", "high", "log", "type", "index", "base", "shipped"}
        unknown = sorted(set(data) - fields)
        if unknown or not {"name", "low", "high"} <= set(data):
            raise ValueError(f"a parameter needs name, low, high (and optionally log, type, index, base, shipped); "
                             f"got {sorted(data)}")
        return cls(**dict(data))


def space_dict(params: Sequence[Param]) -> dict[str, Param]:
    """``{label: param}``; ``ValueError`` when two parameters set the same entry of a setting."""
    out: dict[str, Param] = {}
    taken: dict[str, set] = {}
    for p in params:
        slots = {None} if p.index is None else set(p.index)
        prev = taken.setdefault(p.name, set())
        if prev & slots or (None in prev or (None in slots and prev)):
            raise ValueError(f"parameter {p.label} overlaps another parameter of {p.name}")
        prev |= slots
        out[p.label] = p
    return out


def space_kwargs(space: Mapping[str, Param], values: Mapping[str, float]) -> dict[str, Any]:
    """Constructor keywords of the sampled ``values`` (``{label: value}``): one keyword per ``Param.name``,
    a vector setting rebuilt from its ``base`` with the sampled entries (a JSON-ready list)."""
    out: dict[str, Any] = {}
    for label, p in space.items():
        v = values[label]
        v = int(round(v)) if p.type == "int" else float(v)
        if p.index is None:
            out[p.name] = v
            continue
        vec = list(out.get(p.name, p.base))
        for i in p.index:
            vec[i] = v
        out[p.name] = vec
    return out


def shipped_values(space: Mapping[str, Param]) -> dict[str, float] | None:
    """``{label: shipped value}`` when every parameter has one inside its range, else None."""
    out = {}
    for label, p in space.items():
        if p.shipped is None or not p.low <= p.shipped <= p.high:
            return None
        out[label] = p.shipped
    return out


def around(name: str, value: float, factor: float = 2.0, **kwargs: Any) -> Param:
    """A log-scale ``Param`` over ``[value / factor, value * factor]`` (``value > 0``), shipped at ``value``."""
    return Param(name, value / factor, value * factor, log=True, shipped=value, **kwargs)


__all__ = ["PARAM_TYPES", "Param", "around", "shipped_values", "space_dict", "space_kwargs"]

"""Weights files of the project's models: safetensors tensors + JSON metadata + SHA-256, never pickle.

One format for every model: ``<stem>.safetensors`` (the tensors) and ``<stem>.json`` (what
rebuilds the model, the tensor shapes and the safetensors file's SHA-256), written by
``write_weights`` and read back by ``read_json`` + ``read_tensors`` (which check the hash
before parsing). Two metadata schemas ride on it, both as shipped in ``agents/weights``:

- the RL policies (``agents.rl``): ``format: quad-formation-rl-policy/1``, hash under
  ``sha256``; ``save_policy`` / ``read_policy_metadata`` here, ``agents.rl.load_policy``
  rebuilds the SB3 network;
- the subsystem predictors (``DynamicalRNN``, ``FNNPredictor``): ``save_weights(stem, model,
metadata)`` writes ``<stem>.safetensors`` and ``<stem>.json`` (format
``quad-formation/subsystem-predictor`` v1: architecture, tensor shapes, scaling stats,
the safetensors file's SHA-256, package version, ``metadata``); ``load_weights`` checks
all of it and rebuilds the model (hash under ``safetensors_sha256``).
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from .rnn import (
    A_EPS_PER_S,
    DELTA1,
    DELTA2,
    KAPPA,
    M1,
    M2,
    N_INPUTS,
    N_NEURONS,
    OUTPUT_OFFSET,
    POSITION_TIME_S,
    SUBSYSTEMS,
    DynamicalRNN,
    FNNPredictor,
    RNNWeights,
)

WEIGHTS_FORMAT = "quad-formation/subsystem-predictor"
WEIGHTS_FORMAT_VERSION = 1
RL_FORMAT = "quad-formation-rl-policy/1"


# ---------------------------------------------------------------- the file pair


def weight_paths(prefix: str | Path) -> tuple[Path, Path]:
    """``(<stem>.safetensors, <stem>.json)`` for a stem given with or without either suffix."""
    p = Path(prefix)
    if p.suffix in (".safetensors", ".json"):
        p = p.with_suffix("")
    return p.with_suffix(".safetensors"), p.with_suffix(".json")


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.generic,)):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"metadata value of type {type(obj).__name__} is not JSON-serializable")


def write_weights(prefix: str | Path, tensors: Mapping[str, torch.Tensor], metadata: Mapping[str, Any],
                  hash_key: str, header: dict[str, str] | None = None) -> tuple[Path, Path]:
    """Write ``tensors`` to ``<prefix>.safetensors`` (``header``: its string metadata) and
    ``metadata`` plus the file's SHA-256 under ``hash_key`` to ``<prefix>.json``; returns both paths."""
    from safetensors.torch import save

    st_path, js_path = weight_paths(prefix)
    st_path.parent.mkdir(parents=True, exist_ok=True)
    blob = save(dict(tensors), metadata=header)
    meta = {**metadata, hash_key: hashlib.sha256(blob).hexdigest()}
    text = json.dumps(meta, indent=2, sort_keys=True, default=_json_default)
    st_path.write_bytes(blob)
    js_path.write_text(text + "\n")
    return st_path, js_path


def read_json(js_path: Path) -> Any:
    """The parsed metadata file (``FileNotFoundError`` if missing, ``ValueError`` if not JSON)."""
    try:
        return json.loads(js_path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{js_path}: invalid JSON metadata ({exc})") from exc


def read_tensors(st_path: Path, sha256: str | None, source: str) -> dict[str, torch.Tensor]:
    """The tensors of ``st_path`` after checking its SHA-256 against ``sha256`` (recorded in
    ``source``); ``ValueError`` for a mismatch or a file safetensors cannot parse."""
    from safetensors import SafetensorError
    from safetensors.torch import load

    blob = st_path.read_bytes()
    if hashlib.sha256(blob).hexdigest() != sha256:
        raise ValueError(f"{st_path}: SHA-256 differs from the one in {source}: corrupt, truncated or replaced")
    try:
        return load(blob)
    except (SafetensorError, ValueError, RuntimeError) as exc:
        raise ValueError(f"{st_path}: cannot parse safetensors file ({exc})") from exc


# ---------------------------------------------------------------- RL policies (agents.rl)


def save_policy(policy: nn.Module, prefix: str | Path, metadata: dict[str, Any]) -> tuple[Path, Path]:
    """Write ``policy.state_dict()`` to ``<prefix>.safetensors`` and ``metadata`` (plus tensor
    shapes and the file's SHA-256) to ``<prefix>.json``. Returns both paths."""
    state = {k: v.detach().cpu().contiguous() for k, v in policy.state_dict().items()}
    meta = {**metadata, "tensors": {k: list(v.shape) for k, v in state.items()}}
    return write_weights(prefix, state, meta, hash_key="sha256", header={"format": RL_FORMAT})


def read_policy_metadata(prefix: str | Path) -> dict[str, Any]:
    """The JSON metadata of an RL weights prefix (``ValueError`` with the path if missing or invalid)."""
    _, js_path = weight_paths(prefix)
    if not js_path.is_file():
        raise ValueError(f"RL policy metadata {js_path} not found (weights are <name>.safetensors + <name>.json)")
    meta = read_json(js_path)
    if not isinstance(meta, dict) or meta.get("format") != RL_FORMAT:
        raise ValueError(f"{js_path}: format {meta.get('format') if isinstance(meta, dict) else None!r} "
                         f"is not {RL_FORMAT!r}")
    return meta


def read_policy_tensors(prefix: str | Path, meta: dict[str, Any]) -> dict[str, torch.Tensor]:
    """The state dict of an RL weights prefix, checked against the SHA-256 in ``meta``."""
    st_path, js_path = weight_paths(prefix)
    if not st_path.is_file():
        raise ValueError(f"RL policy weights {st_path} not found")
    return read_tensors(st_path, meta.get("sha256"), js_path.name)


# ---------------------------------------------------------------- subsystem predictors (agents.rnn)


_RNN_CONSTANTS = {"m1": M1, "m2": M2, "delta1": DELTA1, "delta2": DELTA2, "kappa": KAPPA,
                  "output_offset": OUTPUT_OFFSET, "a_eps_per_s": A_EPS_PER_S}


def _architecture(model: nn.Module) -> dict[str, Any]:
    if isinstance(model, DynamicalRNN):
        arch: dict[str, Any] = {"name": "dynamical_rnn", "n_neurons": N_NEURONS, "n_inputs": N_INPUTS,
                                "constants": dict(_RNN_CONSTANTS), "integrator": "midpoint",
                                "n_substeps": model.n_substeps}
    elif isinstance(model, FNNPredictor):
        arch = {"name": "fnn", "hidden": list(model.hidden), "activation": "tanh"}
    else:
        raise ValueError(f"save_weights supports DynamicalRNN and FNNPredictor, got {type(model).__name__}")
    arch.update(subsystem=model.subsystem, dt_s=model.dt_s)
    return arch


def _tensors(model: nn.Module) -> dict[str, torch.Tensor]:
    if isinstance(model, DynamicalRNN):
        t = {"a": model.a, "b": model.b, "w1": model.w1, "w2": model.w2}
    else:
        t = dict(model.layers.state_dict())
    t.update(x_scale=model.x_scale, v_scale=model.v_scale, v_mean=model.v_mean)
    return {k: v.detach().to(torch.float64).contiguous().clone() for k, v in t.items()}


def save_weights(path_stem: str | Path, model: nn.Module,
                 metadata: Mapping[str, Any] | None = None) -> tuple[Path, Path]:
    """Write ``<stem>.safetensors`` and ``<stem>.json``; returns both paths.

    The JSON holds the format, the architecture, tensor shapes, the scaling stats,
    the safetensors file's SHA-256, the package version and ``metadata`` (e.g. the
    training data hash and metrics; must be JSON-serializable).
    """
    tensors = _tensors(model)
    try:
        version = importlib.metadata.version("quad-formation")
    except importlib.metadata.PackageNotFoundError:
        version = "unknown"
    meta = {
        "format": WEIGHTS_FORMAT, "format_version": WEIGHTS_FORMAT_VERSION, "architecture": _architecture(model),
        "tensors": {k: list(v.shape) for k, v in tensors.items()},
        "scaling": {"x_scale": tensors["x_scale"].tolist(), "v_scale": tensors["v_scale"].tolist(),
                    "v_mean": tensors["v_mean"].tolist(),
                    "frame": "anchored at the initial outputs", "position_time_s": POSITION_TIME_S},
        "package_version": version,
        "metadata": dict(metadata or {}),
    }
    return write_weights(path_stem, tensors, meta, hash_key="safetensors_sha256")


def _expected_shapes(arch: Mapping[str, Any]) -> dict[str, list[int]]:
    shapes = {"x_scale": [6], "v_scale": [3], "v_mean": [3]}
    if arch.get("name") == "dynamical_rnn":
        shapes.update(a=[6], b=[6], w1=[6, 6], w2=[6])
    elif arch.get("name") == "fnn":
        sizes = [9] + [int(h) for h in arch.get("hidden", [])] + [6]
        for i, (n_in, n_out) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
            shapes[f"{2 * i}.weight"], shapes[f"{2 * i}.bias"] = [n_out, n_in], [n_out]
    else:
        raise ValueError(f"unknown architecture {arch.get('name')!r}; expected 'dynamical_rnn' or 'fnn'")
    return shapes


def load_weights(path_stem: str | Path, architecture: str | None = None,
                 subsystem: str | None = None) -> tuple[nn.Module, dict[str, Any]]:
    """Load ``(model, json_metadata)`` written by ``save_weights``; never unpickles.

    Raises ``ValueError`` with the reason if the JSON is invalid, the format or
    the architecture (constants, ``architecture``/``subsystem`` if given) does not
    match this code, the safetensors file is corrupt, truncated or differs from
    its recorded hash, or tensor names/shapes/values are inconsistent.
    ``FileNotFoundError`` if a file is missing.
    """
    st_path, js_path = weight_paths(path_stem)
    meta = read_json(js_path)
    if not isinstance(meta, dict) or meta.get("format") != WEIGHTS_FORMAT:
        raise ValueError(f"{js_path}: not a {WEIGHTS_FORMAT} metadata file")
    if meta.get("format_version") != WEIGHTS_FORMAT_VERSION:
        raise ValueError(f"{js_path}: format_version {meta.get('format_version')} != {WEIGHTS_FORMAT_VERSION}")
    arch = meta.get("architecture") or {}
    if architecture is not None and arch.get("name") != architecture:
        raise ValueError(f"{js_path}: architecture {arch.get('name')!r}, expected {architecture!r}")
    if subsystem is not None and arch.get("subsystem") != subsystem:
        raise ValueError(f"{js_path}: subsystem {arch.get('subsystem')!r}, expected {subsystem!r}")
    expected = _expected_shapes(arch)
    if arch.get("subsystem") not in SUBSYSTEMS:
        raise ValueError(f"{js_path}: subsystem {arch.get('subsystem')!r} is not one of {SUBSYSTEMS}")
    rnn_mismatch = arch.get("constants") != _RNN_CONSTANTS or arch.get("integrator") != "midpoint"
    if arch["name"] == "dynamical_rnn" and rnn_mismatch:
        raise ValueError(f"{js_path}: RNN constants/integrator {arch.get('constants')}, {arch.get('integrator')} "
                         f"differ from this code's {_RNN_CONSTANTS}, 'midpoint'")
    if meta.get("tensors") != expected:
        raise ValueError(f"{js_path}: tensor shapes {meta.get('tensors')} do not match the architecture {expected}")
    tensors = read_tensors(st_path, meta.get("safetensors_sha256"), js_path.name)
    if {k: list(v.shape) for k, v in tensors.items()} != expected:
        raise ValueError(f"{st_path}: tensors {sorted(tensors)} do not match the metadata {sorted(expected)}")
    arrays = {k: v.to(torch.float64).numpy() for k, v in tensors.items()}
    if not all(np.all(np.isfinite(v)) for v in arrays.values()):
        raise ValueError(f"{st_path}: non-finite weights")
    scaling = meta.get("scaling", {})
    for key in ("x_scale", "v_scale", "v_mean"):
        if not np.array_equal(np.asarray(scaling.get(key, []), dtype=float), arrays[key]):
            raise ValueError(f"{js_path}: scaling.{key} differs from the safetensors tensor")
    try:
        if arch["name"] == "dynamical_rnn":
            w = RNNWeights(arch["subsystem"], arrays["a"], arrays["b"], arrays["w1"], arrays["w2"],
                           arrays["x_scale"], arrays["v_scale"], arrays["v_mean"], float(arch["dt_s"]),
                           int(arch["n_substeps"]))
            model: nn.Module = DynamicalRNN.from_weights(w)
        else:
            model = FNNPredictor(arch["subsystem"], arrays["x_scale"], arrays["v_scale"], arrays["v_mean"],
                                 float(arch["dt_s"]),
                                 tuple(arch["hidden"]))
            model.layers.load_state_dict({k: torch.as_tensor(v) for k, v in arrays.items() if "." in k})
    except (KeyError, TypeError) as exc:
        raise ValueError(f"{js_path}: incomplete architecture entry ({exc})") from exc
    return model.eval(), meta

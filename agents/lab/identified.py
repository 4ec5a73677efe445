"""RNN-DE-MPC identified on the plant it flies: a harness-only reference row.

The shipped RNN weights were identified on the paper preset's plant (effects scale k = 1). On
another plant (the model-mismatch sweep's k != 1) they are a wrong model of it, which tests the
shipped weights, not the method. ``rnn_mpc/identified`` runs the shipped recipe on the episode's
own plant: ``generate-data``'s dithered identification set (``DataConfig.dithered()``, seed 0)
flown by the PID on that plant, then ``train-rnn``'s fit of both subsystems (seed 0, the RNN
only), and flies RNN-DE-MPC with those weights. The plant enters the identification only, as the
logs of a real quad would; the controller never sees it.

Weights are cached per plant and recipe (``plant_key``) under ``identified_dir()``
(``$QUAD_FORMATION_IDENTIFIED_DIR``, default ``~/.cache/quad-formation/identified``): written into
a temporary folder and renamed into place under a file lock, so parallel workers identify each
plant once and a killed run leaves no half-written weights. About 10 s per plant here.
"""

from __future__ import annotations

import dataclasses
import fcntl
import hashlib
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

from agents.mpc import HierarchicalMPC
from quad_formation_env.config import EnvConfig, PublicConfig

IDENTIFIED_DIR_ENV = "QUAD_FORMATION_IDENTIFIED_DIR"
SEED = 0
"""Seed of the identification data set and of the fit (the shipped weights' seed)."""


def identified_dir() -> Path:
    """Cache folder of identified weights (``$QUAD_FORMATION_IDENTIFIED_DIR`` or the user cache)."""
    env = os.environ.get(IDENTIFIED_DIR_ENV)
    return Path(env) if env else Path.home() / ".cache" / "quad-formation" / "identified"


def _recipe(plant: EnvConfig, data_config=None):
    from .datagen import DataConfig
    from .rnn_training import RNNTrainConfig

    data = data_config or DataConfig.dithered()
    data = dataclasses.replace(data, env_overrides={**data.env_overrides, "params": plant.params,
                                                    "effects": plant.effects})
    return data, [RNNTrainConfig(subsystem=s) for s in ("translational", "rotational")]


def plant_key(plant: EnvConfig, seed: int = SEED, data_config=None) -> str:
    """Hex key of (plant parameters and effects, data and training recipe, seed, package version)."""
    from agents import __version__

    data, train = _recipe(plant, data_config)
    text = repr((data, train, int(seed), __version__))
    return hashlib.sha256(text.encode()).hexdigest()[:20]


def identify(plant: EnvConfig, seed: int = SEED, root: str | Path | None = None, data_config=None) -> Path:
    """Folder with ``rnn_{translational,rotational}.{safetensors,json}`` identified on ``plant``.

    Reuses the cached folder of the same ``plant_key``; otherwise flies the data set, fits both
    subsystems and renames the result into place (under a lock on ``<root>/<key>.lock``).
    ``data_config``: another ``datagen.DataConfig`` (default the dithered set; tests use a small one)."""
    import torch

    from .datagen import generate, save
    from .rnn_training import fit_and_save

    root = Path(root) if root is not None else identified_dir()
    key = plant_key(plant, seed, data_config)
    final = root / key
    names = [f"rnn_{s}.{ext}" for s in ("translational", "rotational") for ext in ("safetensors", "json")]
    if all((final / n).exists() for n in names):
        return final
    root.mkdir(parents=True, exist_ok=True)
    with open(root / f"{key}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file closes, also when the process dies
        if all((final / n).exists() for n in names):  # another worker finished it meanwhile
            return final
        tmp = Path(tempfile.mkdtemp(dir=root, prefix=f".{key}-"))
        threads = torch.get_num_threads()
        try:
            data_cfg, _ = _recipe(plant, data_config)
            arrays, meta = generate(data_cfg, seed=seed)
            data = tmp / "data.npz"
            save(arrays, meta, data)
            torch.set_num_threads(1)  # the same bits whichever process identifies first
            for sub in ("translational", "rotational"):
                fit_and_save(data, sub, tmp, seed, fnn=False, command=f"agents.lab.identified.identify (key {key})")
            data.unlink()  # the data set's metadata (data.json) stays, as provenance
            os.replace(tmp, final)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        finally:
            torch.set_num_threads(threads)
    return final


class IdentifiedRNNMPC(HierarchicalMPC):
    """RNN-DE-MPC (``HierarchicalMPC``, RNN predictor) identified on the episode's plant (``identify``; harness only).

    Args:
        config: the env's ``public_config``.
        plant: the env's full ``EnvConfig``, given by the harness (``harness_plant``).
        **kwargs: as ``HierarchicalMPC`` (not ``weights_dir`` or ``predictor``).
    """

    name = "rnn_mpc/identified"
    harness_plant = True
    """``agents.lab.evaluation.evaluate`` passes ``plant=<EnvConfig>`` to classes that say so."""

    def __init__(self, config: PublicConfig, plant: EnvConfig | None = None, **kwargs: Any) -> None:
        if not isinstance(plant, EnvConfig):
            raise ValueError("IdentifiedRNNMPC needs the env's EnvConfig as plant= (a harness-only reference; "
                             "evaluate('rnn_mpc/identified', ...) passes it)")
        clash = sorted({"weights_dir", "predictor"} & set(kwargs))
        if clash:
            raise ValueError(f"IdentifiedRNNMPC identifies its own weights; do not pass {clash}")
        super().__init__(config, predictor="rnn", weights_dir=identify(plant), **kwargs)

"""agents.weights_io: one safetensors + JSON + SHA-256 implementation reads both shipped formats."""

from __future__ import annotations

import json

import pytest
import torch

from agents import weights_io

WEIGHTS = weights_io.Path(weights_io.__file__).parent / "weights"


def test_reads_the_shipped_rl_format():
    meta = weights_io.read_policy_metadata(WEIGHTS / "ppo_paper")
    tensors = weights_io.read_policy_tensors(WEIGHTS / "ppo_paper.json", meta)
    assert meta["format"] == weights_io.RL_FORMAT
    assert {k: list(v.shape) for k, v in tensors.items()} == meta["tensors"]


@pytest.mark.parametrize("subsystem", ["translational", "rotational"])
def test_reads_the_shipped_predictor_format(subsystem):
    model, meta = weights_io.load_weights(WEIGHTS / f"rnn_{subsystem}", "dynamical_rnn", subsystem)
    assert meta["format"] == weights_io.WEIGHTS_FORMAT and model.subsystem == subsystem


def test_write_read_roundtrip_and_corruption(tmp_path):
    tensors = {"w": torch.arange(6, dtype=torch.float64).reshape(2, 3)}
    st, js = weights_io.write_weights(tmp_path / "m.json", tensors, {"note": "x"}, hash_key="sha", header={"a": "b"})
    meta = weights_io.read_json(js)
    assert meta["note"] == "x" and st.suffix == ".safetensors"
    back = weights_io.read_tensors(st, meta["sha"], js.name)
    assert torch.equal(back["w"], tensors["w"])
    st.write_bytes(st.read_bytes()[:-3])
    with pytest.raises(ValueError, match="SHA-256"):
        weights_io.read_tensors(st, meta["sha"], js.name)
    js.write_text("{not json")
    with pytest.raises(ValueError, match="JSON"):
        weights_io.read_json(js)
    js.write_text(json.dumps({"format": "other"}))
    with pytest.raises(ValueError, match="format"):
        weights_io.read_policy_metadata(js)

"""RNN-DE-MPC: the shipped weights, the RNN predictor inside the DE, a short paper flight."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

import quad_formation_env
from agents.lab.evaluation import evaluate
from agents.mpc import HierarchicalMPC
from agents.predictors import Predictor
from agents.presets import resolve
from agents.rnn import SUBSYSTEMS, AdaptConfig, DynamicalRNN
from agents.rnn_mpc import WEIGHTS_DIR, RNNPredictor, load_rnn_weights

RNNMPC, PaperRNNMPC = resolve("rnn_mpc"), resolve("rnn_mpc/paper")


PLAIN_LAW = AdaptConfig(average_periods=1.0, dead_zone=0.0)
"""The discretized law without averaging or dead-zone: every transition moves the weights."""


@pytest.fixture(scope="module")
def shipped():
    return load_rnn_weights()


def _env_and_mpc(cls=PaperRNNMPC, **kw):
    """The paper's hierarchy: both subsystems' RNNs inside the DE."""
    env = quad_formation_env.parallel_env("paper", **cls.env_overrides())
    mpc = cls(env.public_config, **kw)
    return env, mpc


class _Spy:
    """Records every ``predict`` call of the wrapped predictor (inputs and outputs)."""

    def __init__(self, inner: RNNPredictor) -> None:
        self.inner, self.name, self.calls = inner, inner.name, []

    def predict(self, subsystem, x0, u_seq, agents=None):
        out = self.inner.predict(subsystem, x0, u_seq, agents)
        self.calls.append((subsystem, np.array(x0), np.array(u_seq), None if agents is None else np.array(agents), out))
        return out

    def reset(self):
        self.inner.reset()

    def observe(self, *args):
        self.inner.observe(*args)

    def update(self):
        self.inner.update()


def test_shipped_weights_metadata(shipped):
    weights, metas = shipped
    for sub in SUBSYSTEMS:
        meta = metas[sub]
        assert meta["architecture"]["name"] == "dynamical_rnn" and meta["architecture"]["subsystem"] == sub
        assert len(meta["metadata"]["training_data"]["sha256"]) == 64
        assert meta["package_version"]
        assert meta["metadata"]["training"]["test_rmse"]["h1"]
        assert weights[sub].dt_s == 0.25 and np.all(weights[sub].a < 0)


def test_rnn_mpc_is_a_conventional_mpc_with_the_rnn_predictor():
    env, mpc = _env_and_mpc(RNNMPC)
    assert isinstance(mpc, HierarchicalMPC) and isinstance(mpc.predictor, RNNPredictor)
    assert isinstance(mpc.predictor, Predictor) and not hasattr(mpc.predictor, "compiled_params")
    assert mpc.name == "rnn_mpc" and not mpc.predictor.adapt  # ADAPT_DEFAULT: measured not to help
    assert RNNMPC(env.public_config, adapt=True).predictor.adapt


def test_fast_inference_in_the_optimizer_matches_torch():
    """Every RNN prediction the DE asked for in a control step equals the torch module's (1e-6)."""
    env, mpc = _env_and_mpc(generations=3, adapt=True, adapt_config=PLAIN_LAW)
    spy = _Spy(mpc.predictor)
    mpc.predictor = spy
    obs, _ = env.reset(seed=3)
    for _ in range(4):  # a few steps so that the online law has made each agent's weights differ
        spy.calls.clear()
        obs, *_ = env.step(mpc.act(obs))
    spy.calls.clear()
    mpc.act(obs)
    big = [c for c in spy.calls if c[3] is not None and len(c[3]) > env.public_config.n_quads]
    assert {c[0] for c in big} == set(SUBSYSTEMS)
    w_tr = spy.inner.weights_of("translational", 0).w1
    assert not np.allclose(w_tr, spy.inner.weights_of("translational", 1).w1)  # adapted per agent
    for sub, x0, u, agents, out in big[:2] + big[-2:]:
        for a in np.unique(agents):
            rows = agents == a
            ref = DynamicalRNN.from_weights(spy.inner.weights_of(sub, int(a))).predict_np(x0[rows], u[rows])
            np.testing.assert_allclose(out[rows], ref, rtol=0, atol=1e-6)


def test_adaptation_switch_and_reset(shipped):
    weights, _ = shipped
    rng = np.random.default_rng(0)
    x_prev, x_now = rng.normal(0, 0.5, (3, 6)), rng.normal(0, 0.5, (3, 6))
    u = np.tile([15.0, 0.05, -0.05], (3, 1))
    for adapt in (False, True):
        pred = RNNPredictor(weights, n_agents=3, adapt=adapt, adapt_config=PLAIN_LAW)
        pred.observe("translational", x_prev[:2], u[:2], x_now[:2], np.array([0, 2]))
        pred.update()
        w1 = [pred.weights_of("translational", a).w1 for a in range(3)]
        base = weights["translational"].w1
        assert np.array_equal(w1[1], base)  # agent 1 was not observed
        assert np.array_equal(w1[0], base) != adapt and np.array_equal(w1[2], base) != adapt
        pred.reset()
        assert np.array_equal(pred.weights_of("translational", 0).w1, base)
    with pytest.raises(ValueError, match="agent indices"):
        pred.predict("translational", x_prev, u[:, None], np.array([0, 1, 7]))
    with pytest.raises(ValueError, match="subsystem"):
        pred.predict("yaw", x_prev, u[:, None])


def test_short_paper_flight_no_crash_no_collision():
    res = evaluate("rnn_mpc", "paper", seeds=[0], overrides={"duration_s": 6.0}, record=False)
    m = res.episodes[0].metrics
    assert m["crashes"] == 0 and m["collisions"] == 0
    assert np.isfinite(m["iae"]) and m["min_pair_distance_m"] > 0


def _copy_weights(tmp_path):
    for sub in SUBSYSTEMS:
        for ext in (".safetensors", ".json"):
            shutil.copy(WEIGHTS_DIR / f"rnn_{sub}{ext}", tmp_path / f"rnn_{sub}{ext}")
    return tmp_path


def test_weights_errors(tmp_path):
    env = quad_formation_env.parallel_env("paper", **RNNMPC.env_overrides())
    cfg = env.public_config
    with pytest.raises(FileNotFoundError, match="train-rnn"):
        RNNMPC(cfg, weights_dir=tmp_path)
    d = _copy_weights(tmp_path)
    RNNMPC(cfg, weights_dir=d)  # a faithful copy loads
    blob = bytearray((d / "rnn_rotational.safetensors").read_bytes())
    blob[-3] ^= 0xFF
    (d / "rnn_rotational.safetensors").write_bytes(bytes(blob))
    with pytest.raises(ValueError, match="SHA-256"):
        RNNMPC(cfg, weights_dir=d)
    d = _copy_weights(tmp_path)
    meta = json.loads((d / "rnn_translational.json").read_text())
    meta["architecture"]["constants"]["kappa"] = 0.5
    (d / "rnn_translational.json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="constants"):
        RNNMPC(cfg, weights_dir=d)
    d = _copy_weights(tmp_path)
    for ext in (".safetensors", ".json"):  # the rotational files under the translational name
        shutil.copy(d / f"rnn_rotational{ext}", d / f"rnn_translational{ext}")
    with pytest.raises(ValueError, match="subsystem"):
        RNNMPC(cfg, weights_dir=d)
    d = _copy_weights(tmp_path)
    (d / "rnn_translational.json").write_text("{not json")
    with pytest.raises(ValueError, match="JSON"):
        load_rnn_weights(d)
    slow = quad_formation_env.parallel_env("paper", **{**RNNMPC.env_overrides(), "control_hz": 10.0})
    with pytest.raises(ValueError, match="control_hz=4"):
        RNNMPC(slow.public_config)
    weights, _ = load_rnn_weights()
    with pytest.raises(ValueError, match="control period"):
        RNNPredictor(weights, 5, dt_s=0.1)  # no MPC periods given: the env's rate must be the trained one
    fast = RNNPredictor(weights, 5, periods={"translational": 0.25, "rotational": 0.05})
    assert fast.periods == {"translational": 0.25, "rotational": 0.05}

"""Formation presets, topology validation, per-agent references."""

from __future__ import annotations

import math

import numpy as np
import pytest

from quad_formation_env import PlantEffects, QuadParams, make_config
from quad_formation_env.formation import (
    FORMATIONS,
    Formation,
    attitude_reference,
    check_topology,
    make_topology,
    paper_square,
    position_references,
)


def test_paper_square_matches_section_7_2():
    f = paper_square()
    np.testing.assert_array_equal(f.initial_positions_m, [[0, 5, 0], [10, 5, 0], [5, 0, 0], [0, -5, 0], [10, -5, 0]])
    assert f.leader == 2
    np.testing.assert_array_equal(f.offsets_m[2], [0, 0, 0])
    check_topology(f.adjacency)
    assert f.adjacency[2].sum() == 4 and f.adjacency.sum() == 8  # star around the leader


@pytest.mark.parametrize("name", ["line", "v", "grid"])
@pytest.mark.parametrize("n", [1, 2, 3, 7, 9])
def test_presets_for_any_n(name, n):
    f = FORMATIONS[name](n)
    assert f.n_quads == n
    assert np.all(f.offsets_m[f.leader] == 0)
    check_topology(f.adjacency)
    if n > 1:
        d = np.linalg.norm(f.offsets_m[:, None] - f.offsets_m[None], axis=-1)
        assert d[~np.eye(n, dtype=bool)].min() >= 4.0 - 1e-9  # spacing keeps quads > D_safe apart


@pytest.mark.parametrize("kind", ["star", "ring", "chain", "complete"])
def test_topologies_are_connected(kind):
    check_topology(make_topology(kind, 6, 2))


def test_disconnected_or_invalid_topology_raises():
    adj = np.zeros((4, 4), bool)
    adj[0, 1] = adj[1, 0] = adj[2, 3] = adj[3, 2] = True
    with pytest.raises(ValueError, match="disconnected"):
        check_topology(adj)
    with pytest.raises(ValueError, match="symmetric"):
        check_topology(np.triu(np.ones((3, 3), bool), 1))
    with pytest.raises(ValueError, match="disconnected"):
        Formation(np.zeros((2, 3)), np.zeros((2, 3)), 0, np.zeros((2, 2), bool))
    with pytest.raises(ValueError, match="unknown topology"):
        make_topology("hypercube", 4, 0)


def test_invalid_formations_raise():
    with pytest.raises(ValueError, match="leader's offset"):
        Formation(np.ones((2, 3)), np.zeros((2, 3)), 0)
    with pytest.raises(ValueError, match="out of range"):
        Formation(np.zeros((2, 3)), np.zeros((2, 3)), 5)
    with pytest.raises(ValueError, match="5 quads"):
        make_config("paper", formation="paper_square", n_quads=4)


def test_position_references_follow_remark_1():
    f = paper_square()
    leader = np.array([1.0, 2.0, 3.0])
    now = np.array([0.5, 0.5, 0.5])
    future = np.array([[0.5, 0.5, 0.5], [1.0, 0.0, 1.0], [2.0, -1.0, 1.5]])
    refs = position_references(f, leader, now, future)
    assert refs.shape == (5, 3, 3)
    np.testing.assert_allclose(refs[2], future)  # the leader tracks the trajectory
    for i in (0, 1, 3, 4):
        np.testing.assert_allclose(refs[i], leader + f.offsets_m[i] + (future - now))


def test_attitude_reference_of_hover_is_level_with_psi_r():
    att = attitude_reference(np.zeros((4, 3)), math.pi / 6)
    np.testing.assert_allclose(att, np.tile([0, 0, math.pi / 6], (4, 1)), atol=1e-15)


def test_attitude_reference_tilts_towards_the_acceleration():
    phi, theta, _ = attitude_reference(np.array([2.0, 0.0, 0.0]), 0.0)
    assert theta == pytest.approx(math.atan2(2.0, 9.81)) and phi == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize(
    "overrides, match",
    [
        ({"d_safe_m": 60.0}, "d_safe_m"),
        ({"d_safe_m": -1.0}, "d_safe_m"),
        ({"physics_hz": 10.0, "control_hz": 4.0}, "multiple"),
        ({"action_mode": "joystick"}, "action_mode"),
    ],
)
def test_invalid_configuration_raises(overrides, match):
    with pytest.raises(ValueError, match=match):
        make_config("paper", **overrides)


def test_negative_mass_and_unknown_preset_raise():
    with pytest.raises(ValueError, match="mass_kg"):
        QuadParams(mass_kg=-1.0)
    with pytest.raises(ValueError, match="unknown scenario"):
        make_config("moon_landing")
    with pytest.raises(ValueError):
        PlantEffects(mass_scale=0.0)

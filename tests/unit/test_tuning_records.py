"""The tuning protocol's records: a preset in the protocol takes its tuned file's keywords only when the
protocol's best beat the settings it had, and the comparison tables say how every row was tuned."""

from __future__ import annotations

import json

import pytest

from agents import presets
from agents.lab.tables import hierarchy_table, tuning_note


def _record(path, trial: int, value: float, shipped: float) -> None:
    path.write_text(json.dumps({
        "format": presets.TUNED_FORMAT, "base": "pid", "kwargs": {"position.kp": 1.25}, "trial": trial,
        "value": value, "shipped_value": shipped, "seeds": list(range(100, 120)), "complete_trials": 20,
        "command": "quad-formation tune --policy pid --trials 20"}))


@pytest.fixture
def tuned_dir(tmp_path, monkeypatch):
    monkeypatch.setattr(presets, "TUNED_DIR", tmp_path)
    yield tmp_path
    for name in [n for n in presets.PRESETS if n.startswith("testfamily")]:
        del presets.PRESETS[name]


@pytest.mark.parametrize("trial, value, adopted", [(3, 1.5, True), (0, 1.584, False), (3, 1.6, False)])
def test_tuned_keywords_apply_only_when_the_protocol_beat_the_preset(tuned_dir, trial, value, adopted):
    _record(tuned_dir / "testfamily+a.json", trial, value, 1.584)
    p = presets.register("testfamily/a", "agents.pid:CascadedPID", {"hierarchy": "builtin"}, label="t", summary="t",
                         tuned=True)
    assert p.tuning is not None and p.tuning.adopted is adopted
    assert ("position.kp" in p.kwargs) is adopted and p.kwargs["hierarchy"] == "builtin"
    assert p.tuning.line().startswith("tuned, 20 trials on seeds 100-119" if adopted else "kept, 20 trials")
    assert presets.resolve("testfamily/a").tuning() == p.tuning


def test_a_preset_without_record_or_outside_the_protocol_has_none(tuned_dir):
    _record(tuned_dir / "testfamily+b.json", 3, 1.5, 1.584)
    assert presets.register("testfamily/b", "agents.pid:CascadedPID", label="t", summary="t").tuning is None
    assert presets.register("testfamily/c", "agents.pid:CascadedPID", label="t", summary="t", tuned=True).tuning is None


def test_a_record_of_another_format_is_refused(tuned_dir):
    (tuned_dir / "testfamily+d.json").write_text(json.dumps({"format": "other"}))
    with pytest.raises(ValueError, match="not a tuned preset"):
        presets.register("testfamily/d", "agents.pid:CascadedPID", label="t", summary="t", tuned=True)


def test_the_table_names_how_each_row_was_tuned():
    data = {"policies": ["pid", "ppo"], "cases": [{"label": "paper"}],
            "settings": {"tuning": {"pid": "kept, 20 trials on seeds 100-119: no trial beat its IAE 1.584",
                                    "ppo": "not in the tuning protocol"}}}
    note = tuning_note(data)
    assert "PID: kept, 20 trials on seeds 100-119" in note and "PPO: not in the tuning protocol" in note
    assert tuning_note({"policies": ["pid"], "settings": {}}) == ""
    ep = {"seed": 0, "completed": True, "metrics": {"iae": 1.0}}
    res = {"seeds": [0], "episodes": [ep], "summary": {"violations": {"mean": 1.0, "std": 0.0}}}
    data["results"], data["skipped"] = {"paper": {"pid": res}}, {}
    table = hierarchy_table(data)
    assert table.endswith(note) and table.count("\n| ") == 1  # the one row, then the note


@pytest.mark.parametrize("full, adopted", [(None, False), ({"steps": 6_000_000, "value": 1.2, "shipped_value": 1.25,
                                                            "adopted": True}, True),
                                           ({"steps": 6_000_000, "value": 1.3, "shipped_value": 1.25,
                                             "adopted": False}, False)])
def test_a_trained_family_is_decided_on_its_full_budget(tuned_dir, full, adopted):
    """A trial's weights trained on the reduced budget never become the preset's: only the full-budget retrain
    decides, and its weights ship as the preset's own (no keyword applies)."""
    _record(tuned_dir / "testfamily+e.json", 17, 1.296, 1.331)
    data = json.loads((tuned_dir / "testfamily+e.json").read_text())
    data["kwargs"], data["training"] = {"weights": "/tmp/trial17/ppo_paper"}, {"algorithm": "ppo", "steps": 500000}
    if full is not None:
        data["full_budget"] = full
    (tuned_dir / "testfamily+e.json").write_text(json.dumps(data))
    p = presets.register("testfamily/e", "agents.rl:RLPolicy", label="t", summary="t", tuned=True)
    assert p.tuning.adopted is adopted and "weights" not in p.kwargs
    line = p.tuning.line()
    assert line.startswith(("tuned" if adopted else "kept") + ", 20 trials of 500,000 agent-steps on seeds 100-119")
    assert ("retrained on 6,000,000 agent-steps" in line) is (full is not None)

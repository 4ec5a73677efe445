"""``agents.lab.manifest``: a run records what it wrote; an earlier run's leftovers move aside."""

from __future__ import annotations

import json

from agents.lab.manifest import record_run, snapshot


def _run(folder, names, command, stem="compare"):
    before = snapshot(folder)
    folder.mkdir(exist_ok=True)
    for name in names:
        (folder / name).write_text(f"{name} of {command}\n")
    return record_run(folder, before, command, stem)


def test_rerun_with_fewer_outputs_moves_the_stale_files(tmp_path):
    out = tmp_path / "compare"
    _run(out, ["pid_paper_summary.json", "ppo_paper_summary.json", "compare.json"], "first")
    (out / "notes.txt").write_text("mine\n")  # a file no run wrote
    (out / "episodes").mkdir()
    (out / "episodes" / "pid_seed0.npz").write_text("resume store\n")
    path = _run(out, ["pid_paper_summary.json", "compare.json"], "second")
    manifest = json.loads(path.read_text())
    assert manifest["command"] == "second"
    assert {f["path"] for f in manifest["files"]} == {"pid_paper_summary.json", "compare.json"}
    assert all(len(f["sha256"]) == 64 and f["bytes"] > 0 for f in manifest["files"])
    moved = manifest["moved_from_previous_run"]
    assert moved["files"] == ["ppo_paper_summary.json"]
    assert not (out / "ppo_paper_summary.json").exists()
    assert (out / moved["to"] / "ppo_paper_summary.json").read_text() == "ppo_paper_summary.json of first\n"
    assert (out / "notes.txt").exists() and (out / "episodes" / "pid_seed0.npz").exists()
    assert not list(out.glob("*.tmp"))
    other = _run(out, ["mpc_paper_summary.json"], "evaluate mpc", stem="mpc_paper")  # another run's manifest
    assert other.name == "mpc_paper_manifest.json" and (out / "pid_paper_summary.json").exists()
    assert json.loads(other.read_text())["moved_from_previous_run"] is None


def test_unchanged_files_are_not_claimed_and_a_missing_folder_records_nothing(tmp_path):
    out = tmp_path / "run"
    _run(out, ["a.json"], "first")
    path = _run(out, [], "second")
    assert json.loads(path.read_text())["files"] == []
    assert (out / "a.json").exists() is False  # listed by the first run, not rewritten: moved aside
    assert record_run(tmp_path / "never", {}, "x") is None

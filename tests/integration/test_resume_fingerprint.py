"""Resume reuses only episodes made by the same code: a stored episode whose settings match but whose
code fingerprint differs is flown again (its file overwritten) and said once; the fingerprint follows
every source file and shipped weight of the env and the controllers."""

from __future__ import annotations

import json

import numpy as np

from agents.lab.datagen import DataConfig, generate
from agents.lab.episodes import EpisodeStore, EpisodeTask, is_timing, run_episodes
from agents.lab.provenance import FINGERPRINT_PACKAGES, code_fingerprint, source_sha256


def _metrics(results) -> list[dict]:
    return [{k: v for k, v in e.metrics.items() if not is_timing(k)} for e in results]


def test_source_hash_follows_the_package_sources_and_weights(tmp_path):
    files = {"quad_formation_env/core.py": "x = 1\n", "agents/pid.py": "k = 2\n", "agents/rnn/core.py": "r = 3\n",
             "agents/weights/ppo.safetensors": "w", "agents/cli/options.py": "help = 'a'\n", "README.md": "hi"}
    for rel, text in files.items():
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text(text)
    first = source_sha256(tmp_path)
    assert source_sha256(tmp_path) == first
    for rel in ("quad_formation_env/core.py", "agents/rnn/core.py", "agents/weights/ppo.safetensors"):
        path = tmp_path / rel
        path.write_text(path.read_text() + " ")
        assert source_sha256(tmp_path) != first, rel
        path.write_text(files[rel])
        assert source_sha256(tmp_path) == first
    for rel in ("agents/cli/options.py", "README.md", "agents/__pycache__/pid.cpython-311.pyc"):  # no episode changes
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text("changed")
        assert source_sha256(tmp_path) == first, rel
    (tmp_path / "agents/new.py").write_text("")
    assert source_sha256(tmp_path) != first  # a new module counts too
    (tmp_path / "agents/new.py").unlink()
    (tmp_path / "agents/pid.py").rename(tmp_path / "agents/pid2.py")
    assert source_sha256(tmp_path) != first  # and a renamed one


def test_fingerprint_names_the_version_sources_and_packages():
    fp = code_fingerprint()
    assert fp is code_fingerprint()  # computed once per process
    assert fp["package_version"] and len(fp["source_sha256"]) == 64
    assert set(fp["packages"]) == set(FINGERPRINT_PACKAGES)


def test_an_episode_made_by_other_code_is_flown_again_and_said_once(tmp_path):
    store = EpisodeStore(tmp_path)
    tasks = [EpisodeTask("pid", "paper", s, {"duration_s": 1.0}) for s in range(3)]
    first = run_episodes(tasks, store=store)
    lines: list[str] = []
    again = run_episodes(tasks, store=store, log=lines.append)  # same code: every episode read back
    assert lines == [f"resuming: 3 of 3 episodes read from {tmp_path}"]
    assert [e.metrics for e in again] == [e.metrics for e in first]  # read back exactly
    for seed in (0, 2):  # as if another version of the code had written them
        js = store.paths(tasks[seed])[0]
        data = json.loads(js.read_text())
        data["code"] = {**data["code"], "source_sha256": "0" * 64}
        js.write_text(json.dumps(data))
    names = sorted(p.name for p in tmp_path.iterdir())
    lines.clear()
    third = run_episodes(tasks, store=store, log=lines.append)
    assert lines == ["2 stored episodes were made by other code: flying them again",
                     f"resuming: 1 of 3 episodes read from {tmp_path}"]
    assert _metrics(third) == _metrics(first)
    assert sorted(p.name for p in tmp_path.iterdir()) == names  # the stale files were overwritten
    assert all(json.loads(store.paths(t)[0].read_text())["code"] == code_fingerprint() for t in tasks)
    lines.clear()
    run_episodes(tasks, store=store, log=lines.append)
    assert lines == [f"resuming: 3 of 3 episodes read from {tmp_path}"]
    assert store.lookup(EpisodeTask("pid", "paper", 0, {"duration_s": 2.0}))[1] == "missing"


def test_a_data_set_episode_made_by_other_code_is_flown_again(tmp_path):
    cfg = DataConfig(n_episodes=2, episode_s=2.0)
    arrays, _ = generate(cfg, seed=1, store_dir=tmp_path)
    path = sorted(tmp_path.glob("episode_*.npz"))[0]
    with np.load(path) as data:
        stored = {k: data[k] for k in data.files}
    np.savez(path, **{**stored, "code": np.array('{"source_sha256": "other"}')})
    lines: list[str] = []
    again, _ = generate(cfg, seed=1, store_dir=tmp_path, log=lines.append)
    assert lines == ["1 stored episode was made by other code: flying it again",
                     f"resuming: 1 of 2 episodes read from {tmp_path}"]
    for k in arrays:
        np.testing.assert_array_equal(again[k], arrays[k])

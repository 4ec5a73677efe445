"""``quad-formation compare / sweep / generalize`` and ``scripts/make_results.py`` on short runs.

The default run smoke-tests the commands on a few seconds of flight; missing policies
(modules or shipped weights not there) must be skipped with a warning, never crash.
"""

from __future__ import annotations

import contextlib
import io
import json
import re
import sys
from pathlib import Path

import numpy as np
import pytest

from agents import cli, presets
from agents.lab.compare import Case, compare, generalize, mismatch_sweep
from agents.lab.plots import plot_bars, plot_sweep
from agents.lab.tables import iae_table, metrics_table

SCRIPTS = Path(__file__).resolve().parents[2] / "scripts"
sys.path.insert(0, str(SCRIPTS))
import make_results  # noqa: E402


@pytest.fixture
def broken_policy(monkeypatch):
    """A registry entry whose module does not exist (like a policy not landed yet)."""
    monkeypatch.setitem(presets.PRESETS, "broken", presets.Preset("broken", "agents.no_such_module:Nope", {},
                                                                  "broken", "a policy not landed yet"))
    return "broken"


def _run(argv, capsys):
    code = cli.main(argv)
    out = capsys.readouterr()
    return code, out.out


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Short compare, sweep and generalize runs through the CLI (shared by the tests below)."""
    root = tmp_path_factory.mktemp("runs")
    outputs = {}
    argvs = {
        "compare": ["compare", "--duration", "3", "--seeds", "0", "--policies", "pid,mpc"],
        "sweep": ["sweep", "--policies", "pid", "--scales", "0,2", "--seeds", "0,1", "--duration", "2"],
        "generalize": ["generalize", "--policies", "pid", "--seeds", "0", "--duration", "2"],
    }
    for kind, argv in argvs.items():
        out = root / kind
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            code = cli.main([*argv, "--out", str(out), "--quiet"])
        outputs[kind] = (code, buf.getvalue(), out)
    return outputs


def data_cmd(folder: Path) -> str:
    return json.loads((folder / "compare.json").read_text())["settings"]["command_line"]


def test_compare_smoke(runs):
    code, out, folder = runs["compare"]
    assert code == 0
    assert "| PID |" in out and "| MPC (nominal model) |" in out and "IAE (eq. 48)" in out
    assert "Fig. 9 not computed: pass --fig9" in out and "total wall time" in out
    assert data_cmd(folder) == f"quad-formation compare --policies pid,mpc --seeds 0 --scenario paper --duration 3 " \
        f"--out {folder}"
    data = json.loads((folder / "compare.json").read_text())
    assert set(data["results"]["paper"]) == {"pid", "mpc"} and data["seeds"] == [0]
    assert data["environment"]["packages"]["numpy"] and data["environment"]["cpu_count"]
    names = ("compare_paper_seed0_overlay.png", "pid@paper_seed0_formation_3d.png",
             "mpc@paper_seed0_relative_errors.png", "pid@paper_seed0.npz", "mpc@paper_summary.json", "compare_table.md")
    for name in names:
        assert (folder / name).exists(), name
    manifest = json.loads((folder / "compare_manifest.json").read_text())  # the run records what it wrote
    assert set(names) <= {f["path"] for f in manifest["files"]}
    assert manifest["command"].startswith("quad-formation compare")
    # common random numbers: both controllers flew the same seed for the same number of steps
    steps = {p: r["episodes"][0]["steps"] for p, r in data["results"]["paper"].items()}
    assert steps == {"pid": 12, "mpc": 12}


def test_sweep_and_generalize_cli(runs):
    code, out, folder = runs["sweep"]
    assert code == 0 and "| k=0 |" in out and "| k=2 |" in out and (folder / "sweep_iae.png").exists()
    data = json.loads((folder / "sweep.json").read_text())
    effects = [c["overrides"]["effects"] for c in data["cases"]]
    assert effects[0]["gust_std_mps"] == 0 and effects[1]["gust_std_mps"] > 0
    code, out, folder = runs["generalize"]
    assert code == 0 and "| v, N=7 |" in out and "| grid, N=9 |" in out
    assert (folder / "generalize_iae.png").exists()
    data = json.loads((folder / "generalize.json").read_text())
    n_steps = {c: r["pid"]["episodes"][0]["steps"] for c, r in data["results"].items()}
    assert set(n_steps.values()) == {8}


def test_missing_policy_is_skipped_with_a_warning(broken_policy, tmp_path, capsys):
    code, out = _run(["compare", "--duration", "2", "--seeds", "0", "--policies", f"pid,{broken_policy}",
                      "--no-plots", "--quiet", "--out", str(tmp_path)], capsys)
    assert code == 0
    assert re.search(r"^warning: skipping broken on paper: ModuleNotFoundError", out, re.M)
    assert "broken on paper: skipped" in (tmp_path / "compare_table.md").read_text()
    data = json.loads((tmp_path / "compare.json").read_text())
    assert list(data["results"]["paper"]) == ["pid"] and "broken" in data["skipped"]["paper"]
    assert not list(tmp_path.glob("*.png"))


def test_all_policies_skipped_exits_1(broken_policy, tmp_path, capsys):
    code, out = _run(["compare", "--duration", "2", "--seeds", "0", "--policies", broken_policy, "--no-plots",
                      "--quiet", "--out", str(tmp_path)], capsys)
    assert code == 1 and "warning: skipping broken" in out


@pytest.mark.parametrize("argv, expect", [
    (["compare", "--policies", "nope"], "unknown policy"),
    (["compare", "--effects-scale", "-1"], "--effects-scale must be >= 0"),
    (["compare", "--set", "no_such_field=1"], "no_such_field"),
    (["compare", "--scenario", "nope"], "unknown scenario"),
    (["sweep", "--scales", "0,-1"], "non-negative numbers"),
    (["generalize", "--duration", "0"], "--duration must be > 0"),
])
def test_bad_arguments_exit_2(argv, expect, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main([*argv, "--quiet"])
    assert exc.value.code == 2 and expect in capsys.readouterr().err


def test_library_tables_and_plots(tmp_path):
    logs: list[str] = []
    study = compare(["pid"], "line", [0, 1], {"duration_s": 1.0}, progress=False, log=logs.append)
    data = study.to_dict()
    table = metrics_table(data)
    assert table.splitlines()[0].startswith("| controller | IAE (eq. 48) |") and " ± " in table
    assert "2/2" in table and not logs
    sweep = mismatch_sweep(["pid"], [0.0, 1.0], [0], overrides={"duration_s": 1.0}, progress=False)
    assert plot_sweep(sweep.to_dict(), tmp_path / "s.png").stat().st_size > 0
    gen = generalize(["pid", "ppo"], [Case("v, N=7", "v", {"n_quads": 7})], [0], {"duration_s": 1.0},
                     progress=False, log=logs.append)
    text = iae_table(gen.to_dict(), head="case")
    assert "| v, N=7 |" in text and "n/a" in text and "PPO on v, N=7: skipped" in text  # PPO: 5 quads or no weights
    assert logs and logs[0].startswith("warning: skipping ppo on v, N=7")
    assert plot_bars(gen.to_dict(), tmp_path / "b.png").stat().st_size > 0


def test_make_results_builds_the_page(runs, tmp_path):
    folders = {kind: runs[kind][2] for kind in ("compare", "sweep", "generalize")}
    (tmp_path / "docs" / "figures").mkdir(parents=True)
    (tmp_path / "docs" / "figures" / "env_render.png").write_bytes(b"not ours")
    (tmp_path / "docs" / "figures" / "sweep_old.png").write_bytes(b"stale")
    doc = make_results.build(folders, tmp_path / "docs" / "results.md", tmp_path / "docs" / "figures")
    text = doc.read_text()
    assert "Table 4" in text and "1.3983" in text and "2.3453" in text
    assert "quad-formation sweep" in text and "stable-baselines3" in text and "cores" in text
    links = re.findall(r"!\[[^\]]*\]\((figures/[^)]+)\)", text)
    assert "figures/compare_overlay.png" in links and "figures/sweep_iae.png" in links
    for link in links:
        path = doc.parent / link
        assert path.exists() and path.stat().st_size < make_results.MAX_BYTES, link
    assert (doc.parent / "figures" / "env_render.png").exists()  # other figures in the folder stay
    assert not (doc.parent / "figures" / "sweep_old.png").exists()  # stale ones of this page go
    # a missing run is reported with its command instead of failing
    empty = make_results.build({k: tmp_path / "none" for k in folders}, tmp_path / "r2.md", tmp_path / "f2")
    assert "Not run yet: `quad-formation compare --seeds 0-9" in empty.read_text()
    assert "Not run yet: `python scripts/sweep_mpc_weights.py`" in empty.read_text()


def test_make_results_tuning_section_reads_the_stability_check(tmp_path):
    per_seed = {"study 1": {"iae": {"0": 1.0, "1": 1.2}}, "study 2": {"iae": {"0": 1.1, "1": 1.3}}}
    check = {"seeds": [0, 1], "studies": ["s100-119", "s120-139"], "command": "python scripts/tuning_stability.py x",
             "presets": {"mpc": {"per_seed": per_seed, "difference": {"mean": -0.1, "half_width": 0.03,
                                                                     "stable": False}}}}
    (tmp_path / "stability.json").write_text(json.dumps(check))
    folders = {k: tmp_path / "none" for k in make_results.RUNS}
    text = make_results.build(folders, tmp_path / "r.md", tmp_path / "f", tmp_path / "stability.json").read_text()
    assert "## 7. Tuning protocol" in text
    assert "| `mpc` | 1.1000 | 1.2000 | 9.1 % | -0.1000 ± 0.0300 | no |" in text
    assert "`python scripts/tuning_stability.py x`" in text
    for preset in (p for p in make_results.PRESETS.values() if p.tuned):  # one row per preset of the protocol
        assert f"| `{preset.name}` |" in text
    missing = make_results.build(folders, tmp_path / "r2.md", tmp_path / "f2", tmp_path / "absent.json")
    assert "Stability check not run yet" in missing.read_text()


def test_fig9_hook_is_called_once_and_reused(tmp_path, monkeypatch):
    import types

    from agents.lab import compare as compare_mod

    src = tmp_path / "fake_fig9.py"
    src.write_text("# stand-in for agents.lab.prediction_report\n")
    calls = []

    def prediction_comparison(out_dir):
        calls.append(out_dir)
        path = Path(out_dir) / "fig9_prediction.png"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(b"png")
        return [path]

    module = types.ModuleType("fake_fig9")
    module.__file__ = str(src)
    module.prediction_comparison = prediction_comparison
    monkeypatch.setitem(sys.modules, "fake_fig9", module)
    hooks = (("no_such_fig9_module", "x"), ("fake_fig9", "prediction_comparison"))
    monkeypatch.setattr(compare_mod, "FIG9_HOOKS", hooks)
    paths, note = compare_mod.prediction_figure(tmp_path / "out", compute=False)
    assert paths == [] and "pass --fig9" in note and not calls
    paths, note = compare_mod.prediction_figure(tmp_path / "out")
    assert [p.name for p in paths] == ["fig9_prediction.png"] and "reused" not in note and len(calls) == 1
    from agents.lab import manifest

    before = manifest.snapshot(tmp_path / "out")
    paths, note = compare_mod.prediction_figure(tmp_path / "out", compute=False)
    assert "reused" in note and len(calls) == 1 and paths[0].exists()
    manifest.record_run(tmp_path / "out", before, "compare --fig9", "compare")  # a reused figure is an output
    assert manifest.snapshot(tmp_path / "out").keys() >= {"fig9_prediction.png"}
    assert "fig9_prediction.png" in (tmp_path / "out" / "compare_manifest.json").read_text()
    src.write_text("# changed\n")  # a change of the report's source recomputes it
    compare_mod.prediction_figure(tmp_path / "out")
    assert len(calls) == 2
    monkeypatch.setattr(compare_mod, "FIG9_HOOKS", (("no_such_fig9_module", "x"),))
    paths, note = compare_mod.prediction_figure(tmp_path / "out2")
    assert paths == [] and note.startswith("Fig. 9 skipped: no prediction-comparison function found")


def test_compare_without_policies_prints_the_two_tables(tmp_path, capsys):
    """No --policies: table 1 over the built-in inner loop, table 2 the hierarchy vs a PID at the same
    rate; each row names its loops and rates, violations beside IAE, the paired ratio to the PID."""
    code, out = _run(["compare", "--duration", "1", "--seeds", "0,1", "--no-plots", "--quiet", "--hierarchy", "paper",
                      "--out", str(tmp_path)], capsys)
    assert code == 0
    t1, t2 = out.split("Full hierarchies compared")
    assert "Outer loops compared" in t1 and "built-in attitude PD 100 Hz" in t1 and "| PID |" in t1
    assert "IAE / PID (paired, 95 % CI)" in t1 and "share of rate samples" in t1
    assert "rotational DE-MPC 4 Hz" in t2 and "attitude PID 4 Hz" in t2 and "MPC (paper: both 4 Hz)" in t2
    first = json.loads((tmp_path / "compare.json").read_text())
    second = json.loads((tmp_path / "compare_hierarchy.json").read_text())
    assert first["policies"] == ["pid", "mpc", "rnn_mpc", "ppo"]
    assert second["policies"] == ["pid/paper", "mpc/paper", "rnn_mpc/paper"]
    assert "--hierarchy paper" in second["settings"]["command_line"]
    res = second["results"]["paper"]
    ratio = [e["metrics"]["iae"] / p["metrics"]["iae"] for e, p in zip(res["mpc/paper"]["episodes"],
                                                                        res["pid/paper"]["episodes"], strict=True)]
    assert f"{np.mean(ratio):.4g}" in t2


def test_paired_ratio_interval():
    from agents.lab.tables import paired_ratio

    def result(values):
        return {"episodes": [{"seed": s, "metrics": {"iae": v}} for s, v in enumerate(values)]}

    mean, lo, hi = paired_ratio(result([1.0, 2.0, 3.0]), result([2.0, 2.0, 2.0]))
    assert mean == pytest.approx(1.0) and lo == pytest.approx(1 - 4.302653 * 0.5 / 3 ** 0.5, rel=1e-5)
    assert hi == pytest.approx(2 - lo)
    assert np.isnan(paired_ratio(result([1.0]), result([2.0]))[1])


def test_weight_sweep_script_smoke(tmp_path, capsys):
    """scripts/sweep_mpc_weights.py: the grid, the diverged flag relative to the best, the table."""
    import sweep_mpc_weights

    code = sweep_mpc_weights.main(["--q-velocities", "0,1", "--rhos", "0.5", "--terminal-scales", "default",
                                   "--seeds", "100", "--duration", "1", "--out", str(tmp_path), "--quiet"])
    out = capsys.readouterr().out
    assert code == 0 and "| q_velocity \\ rho | 0.5 |" in out
    data = json.loads((tmp_path / "weight_sweep.json").read_text())
    assert [(c["q_velocity"], c["rho"]) for c in data["cells"]] == [(0.0, 0.5), (1.0, 0.5)]
    best = min(c["iae_mean"] for c in data["cells"])
    assert data["best"]["None"] == best
    assert all(c["diverged"] == (c["iae_mean"] > 2 * best) for c in data["cells"])

"""The ``quad-formation`` console script: smoke runs on short scenarios, help texts, errors, extension."""

from __future__ import annotations

import argparse
import importlib.util
import json
import subprocess
import sys

import numpy as np
import pytest

from agents import cli


def _run(argv, capsys):
    code = cli.main(argv)
    out = capsys.readouterr()
    return code, out.out, out.err


def _exit_code(argv, capsys) -> tuple[int, str]:
    with pytest.raises(SystemExit) as exc:
        cli.main(argv)
    return exc.value.code, capsys.readouterr().err


def test_evaluate_smoke(tmp_path, capsys):
    code, out, _ = _run(["evaluate", "--duration", "2", "--seeds", "0-1", "--out", str(tmp_path), "--quiet"], capsys)
    assert code == 0
    assert "iae" in out and "completed episodes: 2/2" in out
    names = {p.name for p in tmp_path.iterdir()}
    assert {"pid@paper_seed0.npz", "pid@paper_seed1.npz", "pid@paper_summary.json", "pid@paper_table.txt",
            "pid@paper_seed0_formation_3d.png", "pid@paper_seed0_states.png", "pid@paper_manifest.json"} <= names
    listed = {f["path"] for f in json.loads((tmp_path / "pid@paper_manifest.json").read_text())["files"]}
    files = {p.name for p in tmp_path.iterdir() if p.is_file()}  # episodes/ is the resume store, not listed
    assert listed == files - {"pid@paper_manifest.json"}
    summary = json.loads((tmp_path / "pid@paper_summary.json").read_text())
    assert summary["seeds"] == [0, 1] and summary["episodes"][0]["steps"] == 8


def test_evaluate_with_options(tmp_path, capsys):
    code, out, _ = _run(["evaluate", "--policy", "pid", "--scenario", "line", "--duration", "2",
                         "--seeds", "3", "--set", "initial_position_std_m=0", "--policy-arg", "gains=tuned",
                         "--no-plots", "--out", str(tmp_path), "--quiet"], capsys)
    assert code == 0 and "pid on 'line', seeds 3" in out
    assert not list(tmp_path.glob("*.png"))


def test_mpc_settings_as_policy_args(tmp_path, capsys):
    """An MPC's ``MPCConfig`` fields are --policy-arg keywords (JSON lists become tuples) and reach the policy."""
    argv = ["evaluate", "--policy", "mpc/fast", "--duration", "1", "--seeds", "0", "--no-plots", "--quiet"]
    iae = {}
    for name, extra in (("default", []), ("tuned", ["--policy-arg", "q_rate=[0.01,0.01,0.01]",
                                                    "--policy-arg", "generations=3"])):
        code, _, _ = _run([*argv, *extra, "--out", str(tmp_path / name)], capsys)
        assert code == 0
        summary = json.loads((tmp_path / name / "mpc+fast@paper_summary.json").read_text())
        iae[name] = summary["episodes"][0]["metrics"]["iae"]
    assert iae["tuned"] != iae["default"]


@pytest.mark.parametrize("argv, expect", [
    (["evaluate", "--policy", "nope"], ["unknown policy 'nope'", "pid", "mpc/fast", "package.module:attr"]),
    (["evaluate", "--scenario", "nope"], ["unknown scenario 'nope'", "paper", "figure_eight"]),
    (["evaluate", "--set", "no_such_field=1"], ["no_such_field", "duration_s"]),
    (["evaluate", "--set", "action_mode=thrust_torque"], ["conflict"]),
    (["evaluate", "--seeds", "3-1"], ["invalid seeds"]),
    (["evaluate", "--duration", "-1"], ["must be > 0"]),
    (["evaluate", "--policy-arg", "gains=nope"], ["unknown gain set", "tuned"]),
    (["evaluate", "--seeds", "0", "--plot-seed", "4"], ["--plot-seed"]),
    (["render", "--out", "x.avi"], [".gif or .mp4"]),
    (["generate-data", "--hold", "9", "5"], ["MIN <= MAX"]),
    (["generate-data", "--gains", "nope"], ["invalid choice"]),
    (["no-such-command"], ["invalid choice"]),
    ([], ["required"]),
])
def test_bad_arguments_exit_2_with_the_valid_values(argv, expect, capsys):
    code, err = _exit_code(argv + ["--quiet"] if argv and argv[0] != "no-such-command" else argv, capsys)
    assert code == 2
    for text in expect:
        assert text in err


def test_every_option_has_help(capsys):
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    assert set(sub.choices) == {c.name for c in cli.COMMANDS} >= {"evaluate", "generate-data", "render"}
    for name, p in sub.choices.items():
        for action in p._actions:
            assert action.help, f"{name}: option {action.option_strings} has no help"
        with pytest.raises(SystemExit) as exc:
            cli.main([name, "--help"])
        assert exc.value.code == 0
        assert "--" in capsys.readouterr().out


def test_generate_data_smoke(tmp_path, capsys):
    out = tmp_path / "d.npz"
    code, text, _ = _run(["generate-data", "--out", str(out), "--episodes", "3", "--episode-seconds", "6",
                          "--seed", "5", "--quiet"], capsys)
    assert code == 0 and "3 episodes x 24 steps" in text
    meta = json.loads(out.with_suffix(".json").read_text())
    assert meta["seed"] == 5 and meta["n_episodes"] == 3
    with np.load(out) as data:
        assert data["translational_states"].shape == (3, 25, 6)


def test_render_gif(tmp_path, capsys):
    import imageio.v3 as iio

    out = tmp_path / "ep.gif"
    code, text, _ = _run(["render", "--duration", "1", "--out", str(out), "--every", "2", "--quiet"], capsys)
    assert code == 0 and "wrote 3 frames" in text
    frames = iio.imread(out, index=None)
    assert frames.shape[0] == 3 and frames.shape[-1] in (3, 4)


_HAS_FFMPEG = any(importlib.util.find_spec(m) is not None for m in ("imageio_ffmpeg", "av"))


@pytest.mark.skipif(_HAS_FFMPEG, reason="ffmpeg bindings installed")
def test_render_mp4_without_ffmpeg_is_a_clear_error(tmp_path, capsys):
    code, _, err = _run(["render", "--duration", "0.5", "--out", str(tmp_path / "e.mp4"), "--quiet"], capsys)
    assert code == 1 and "imageio-ffmpeg" in err and "GIF" in err


def test_parse_seeds():
    assert cli.parse_seeds("0-3,7") == [0, 1, 2, 3, 7]
    assert cli.parse_seeds("5") == [5]
    for bad in ("", "a", "-1", "4-2"):
        with pytest.raises(argparse.ArgumentTypeError):
            cli.parse_seeds(bad)


def test_a_new_subcommand_is_one_row(monkeypatch, capsys):
    seen = {}

    def add(p):
        p.add_argument("--n", type=int, default=1, help="how many")

    def run(args):
        seen["n"] = args.n
        return 0

    monkeypatch.setattr(cli, "COMMANDS", (*cli.COMMANDS, cli.Subcommand("count-sheep", "train it", add, run)))
    assert cli.main(["count-sheep", "--n", "3"]) == 0 and seen == {"n": 3}


def test_python_dash_m_works():
    proc = subprocess.run([sys.executable, "-m", "agents.cli", "--help"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0 and "evaluate" in proc.stdout and "generate-data" in proc.stdout

"""Regenerate ``docs/results.md`` and ``docs/figures/`` from the saved comparison runs.

Usage::

    nice -n 10 python scripts/make_results.py --run --no-resume  # run the experiments, then write the page
    python scripts/make_results.py                               # only rebuild the page from the saved JSON

It reads the JSON files that the runs of ``RUNS`` write (``--run`` runs them first, through
``agents.cli.main`` and ``scripts/sweep_mpc_weights.py``):

    quad-formation compare --seeds 0-9 --fig9   -> results/compare/compare.json, compare_hierarchy.json (+ Fig. 9)
    quad-formation compare --policies pid,mpc_paper,rnn_mpc_paper --seeds 0-9 -> results/compare_paper/
    quad-formation compare --policies pid/fast-rate-limited,mpc/fast-rate-limited --seeds 0-9
                                                -> results/rate_limits/
    python scripts/sweep_mpc_weights.py         -> results/weight_sweep/weight_sweep.json
    quad-formation sweep                        -> results/sweep/sweep.json        (+ sweep_iae.png)
    quad-formation generalize                   -> results/generalize/generalize.json (+ generalize_iae.png)

and writes ``docs/results.md``: the tables (``agents.lab.tables.hierarchy_table`` /
``metrics_table`` / ``iae_table``, ``agents.lab.weight_sweep.weight_table``), the paper's Table 4
next to ours, the embedded figures (copied to
``docs/figures/``, re-encoded as 256-colour PNGs when larger than 200 KB), the exact
commands, seeds, package versions and machine that each run recorded. Every number on
the page comes from those files; nothing measured is written here by hand. A run that is
missing gets a line with the command that produces it.
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from agents.lab.files import run_stem
from agents.lab.formatting import fmt, seed_text
from agents.lab.tables import PAPER_TABLE4, hierarchy_table, iae_table, label, mean_std
from agents.lab.weight_sweep import weight_table
from agents.presets import PRESETS, TUNED_DIR, file_stem, public_presets

ROOT = Path(__file__).resolve().parents[1]
EVAL_SEEDS = "0-9"
RATE_LIMIT_POLICIES = "pid/fast-rate-limited,mpc/fast-rate-limited"
PAPER_POLICIES = "pid/paper,mpc/paper,rnn_mpc/paper"
RUNS = {
    "compare": ("results/compare", "compare.json", ["compare", "--seeds", EVAL_SEEDS, "--fig9"]),
    "compare_paper": ("results/compare_paper", "compare.json",
                      ["compare", "--policies", PAPER_POLICIES, "--seeds", EVAL_SEEDS, "--no-plots"]),
    "rate_limits": ("results/rate_limits", "compare.json",
                    ["compare", "--policies", RATE_LIMIT_POLICIES, "--seeds", EVAL_SEEDS, "--no-plots"]),
    "weight_sweep": ("results/weight_sweep", "weight_sweep.json", None),
    "sweep": ("results/sweep", "sweep.json", ["sweep"]),
    "generalize": ("results/generalize", "generalize.json", ["generalize"]),
}
"""kind -> (default folder, JSON file it writes there, ``quad-formation`` arguments; None: the weight
sweep script ``scripts/sweep_mpc_weights.py``)."""
TITLES = {"compare": "1. Controllers compared", "compare_paper": "2. The paper's literal hierarchy",
          "rate_limits": "3. Rate-limit handling", "weight_sweep": "4. Robustness of the MPC weights",
          "sweep": "5. Model mismatch sweep", "generalize": "6. Generalization"}
FIGURE_KINDS = ("formation_3d", "states", "relative_errors")
"""Per-controller figures embedded (Figs. 12, 11/13, 14); ``inputs`` stays in the run folder."""
MAX_BYTES = 200_000
T975 = {1: 12.71, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571, 6: 2.447, 7: 2.365, 8: 2.306, 9: 2.262, 10: 2.228,
        15: 2.131, 20: 2.086, 30: 2.042}
"""Two-sided 95 % Student t quantiles by degrees of freedom (between entries the next lower one is used)."""
STABILITY = "results/tuning_stability.json"
"""What ``scripts/tuning_stability.py --out`` wrote for section 7 (the second study on other tuning seeds)."""
RL_BENCHMARK = "results/rl-benchmark"
RL_COMMAND = ("quad-formation rl-benchmark --algos ppo,sac,td3,mappo,ippo,a2c --seeds 0-2 --workers 2 "
              "--references pid,mpc,ppo --out " + RL_BENCHMARK)
"""Section 8's folder (``quad-formation rl-benchmark --out``; not among ``RUNS``: hours, run it on its own)."""
OWN_PREFIXES = ("compare_", "sweep_", "generalize_", "fig9_", "rl_benchmark_")
"""Names of the figures this script writes into ``docs/figures`` (other files there are left alone)."""


def copy_figure(src: Path, dst: Path) -> Path:
    """Copy a PNG re-encoded with a 256-colour palette (Pillow; line plots lose nothing visible
    and shrink 2-3x), the original if that is smaller; warn above ``MAX_BYTES``."""
    from PIL import Image

    dst.parent.mkdir(parents=True, exist_ok=True)
    with Image.open(src) as im:
        im.convert("RGB").quantize(colors=256).save(dst, optimize=True)
    if dst.stat().st_size > src.stat().st_size:
        shutil.copyfile(src, dst)
    if dst.stat().st_size > MAX_BYTES:
        print(f"warning: {dst} is {dst.stat().st_size // 1000} KB (> {MAX_BYTES // 1000} KB)", file=sys.stderr)
    return dst


def load(folder: Path | None, kind: str) -> dict | None:
    if folder is None:
        return None
    path = folder / RUNS[kind][1]
    return json.loads(path.read_text()) if path.exists() else None


def command(kind: str) -> str:
    """The command that writes ``kind``'s JSON with the defaults."""
    argv = RUNS[kind][2]
    return "python scripts/sweep_mpc_weights.py" if argv is None else " ".join(["quad-formation", *argv])


@dataclass
class Target:
    """Where one section's figures come from (``folder``) and go (``figs``, linked as ``rel/<name>``)."""

    folder: Path
    figs: Path
    rel: str
    made: list[str]
    runs: dict | None = None
    """Every run's data (for sections that refer to another run)."""

    def figure(self, src_name: str, name: str, alt: str) -> str | None:
        """Copy ``folder/src_name`` to ``figs/name``; the markdown image, or None when missing."""
        src = self.folder / src_name
        if not src.exists():
            return None
        self.made.append(copy_figure(src, self.figs / name).name)
        return f"![{alt}]({self.rel}/{name})"


def compare_section(data: dict, t: Target) -> list[str]:
    case = data["cases"][0]
    res = data["results"][case["label"]]
    s = data["settings"]
    second = _load_file(t.folder / "compare_hierarchy.json")
    out = ["## 1. Controllers compared on the paper scenario", "",
           f"Scenario `{case['scenario']}`, overrides {_overrides(case['overrides'])}, seeds "
           f"{seed_text(data['seeds'])} (the same disturbance realization for every controller: common "
           f"random numbers). Mean ± std over seeds; the IAE ratio is paired by seed against the first row, with "
           f"a 95 % Student t interval; every figure, violations included, on the paper's 4 Hz grid "
           f"(3000 rate samples per episode); `completed` = episodes flown to the end without a crash.", "",
           "### 1a. Outer loops compared: every controller over the same inner loop", "",
           "The env's built-in attitude PD (100 Hz, `translational` action mode) closes the rotational loop "
           "for every controller, so only the outer loops differ.", "", hierarchy_table(data), ""]
    if second:
        out += [f"### 1b. Full hierarchies compared ({second['settings'].get('hierarchy', 'fast')})", "",
                "The translational DE-MPC (4 Hz, H_p 3, H_u 2) over a rotational DE-MPC at 20 Hz, against a "
                "cascaded PID whose attitude loop runs at the same rate.", "", hierarchy_table(second), ""]
    out += [f"Episodes took {data['wall_s'] + (second or {}).get('wall_s', 0.0):.0f} s in all; the whole "
            f"command (with figures) {s.get('command_wall_s', float('nan')):.0f} s on the machine below.", ""]
    seed = data["seeds"][0]
    img = t.figure(f"compare_{case['scenario']}_seed{seed}_overlay.png", "compare_overlay.png", "overlay")
    if img:
        out += [f"### Leader tracking, all controllers (seed {seed}; cf. Fig. 11)", "", img, ""]
    for pol in (p for p in data["policies"] if p in res):
        stem = run_stem(pol, res[pol]["scenario"])
        shown = [t.figure(f"{stem}_seed{seed}_{kind}.png", f"compare_{file_stem(pol)}_{kind}.png",
                          f"{label(pol)} {kind}")
                 for kind in FIGURE_KINDS]
        shown = [x for x in shown if x]
        if shown:
            out += [f"### {label(pol)} (seed {seed}): Fig. 12 formation, Figs. 11/13 leader states, "
                    f"Fig. 14 relative errors", "", *shown, ""]
    out += ["### RNN prediction accuracy (Fig. 9)", "", s.get("fig9", "not produced (run with figures)"), ""]
    for name in s.get("fig9_files", []):
        if name.endswith(".md") and (t.folder / name).exists():  # the RMSE table, without its heading
            body = [x for x in (t.folder / name).read_text().splitlines() if not x.startswith("# ")]
            out += [*body, ""]
        elif name.endswith(".png"):
            img = t.figure(name, name, "Fig. 9 prediction comparison")
            out += [img, ""] if img else []
    if not any(p in res for p in ("mpc_paper", "rnn_mpc_paper")) and not (t.runs or {}).get("compare_paper"):
        out += [*table4(data), ""]  # otherwise section 2 has it, for the literal hierarchy
    return out


def _load_file(path: Path) -> dict | None:
    return json.loads(path.read_text()) if path.exists() else None


def paper_section(data: dict, t: Target) -> list[str]:
    out = ["## 2. The paper's literal hierarchy: both MPCs at 4 Hz", "",
           "The first release's MPC (`mpc/paper`, `rnn_mpc/paper`: rotational DE-MPC at 4 Hz with Table 3's budget, "
           "Table 2 rate penalties, the one-period tilt delay model, no terminal cost) against the PID with its "
           f"4 Hz deadbeat attitude law, seeds {seed_text(data['seeds'])}.", "", hierarchy_table(data), ""]
    return out + [*table4(data), "", f"Episodes took {data['wall_s']:.0f} s in all.", ""]


def rate_limit_section(data: dict, t: Target) -> list[str]:
    return ["## 3. Rate-limit handling", "",
            "Eqs. (12b)/(15) constrain the rotational outputs (angles) only (`rate_limits=\"angles\"`, the default); "
            "`mpc/fast-rate-limited` also S-penalizes predicted Euler rates beyond Table 2's 1 rad/s "
            "(`rate_limits=\"table2\"`); `pid/fast-rate-limited` clamps its attitude PD's rate setpoint to 1 rad/s. "
            f"All over a 20 Hz rotational loop, seeds {seed_text(data['seeds'])}; the angles-only MPC and the "
            "unclamped PID are in table 1b (same seeds).", "", hierarchy_table(data), "",
            f"Episodes took {data['wall_s']:.0f} s in all.", ""]


def weight_section(data: dict, t: Target) -> list[str]:
    out = ["## 4. Robustness of the MPC weights", "",
           f"`{data['policy']}` over the grid q_velocity x rho on the tuning seeds {seed_text(data['seeds'])} (not "
           "the evaluation seeds), with the LQR terminal cost (eq. 33e relaxed; the default scale) and without it "
           f"(scale 0). A setting is *diverged* when its mean IAE exceeds {data['settings']['diverged_factor']:g}x "
           "the best of its terminal scale.", "", weight_table(data), ""]
    n_div = {str(k): sum(c["diverged"] for c in data["cells"] if c["terminal_scale"] == k)
             for k in data["settings"]["terminal_scales"]}
    out += ["Diverged settings: " + ", ".join(f"terminal scale {'default' if k == 'None' else k}: {v} of "
                                               f"{len(data['cells']) // len(n_div)}" for k, v in n_div.items())
            + f". The sweep took {data['wall_s']:.0f} s.", ""]
    return out


def table4(data: dict) -> list[str]:
    """The paper's Table 4 next to our IAE for the same two controllers (the literal 4 Hz hierarchy
    ``mpc/paper`` / ``rnn_mpc/paper`` where the run has it, else ``mpc`` / ``rnn_mpc``)."""
    res = data["results"][data["cases"][0]["label"]]
    rows = ["### The paper's Table 4 next to ours", "", "| controller | paper IAE | our IAE (mean ± std) |",
            "|---|---|---|"]
    ours = {}
    literal = any(p in res for p in ("mpc/paper", "rnn_mpc/paper"))
    for pol, paper in PAPER_TABLE4.items():
        key = f"{pol}/paper" if literal else pol
        if key in res:
            ours[pol] = float(res[key]["summary"]["iae"]["mean"])
            rows.append(f"| {label(key)} | {paper} | {mean_std(res[key], 'iae')} |")
        else:
            why = data["skipped"].get(data["cases"][0]["label"], {}).get(pol, "not run")
            rows.append(f"| {label(pol)} | {paper} | n/a ({why}) |")
    paper_ratio = PAPER_TABLE4["mpc"] / PAPER_TABLE4["rnn_mpc"]
    rows.append("")
    if len(ours) == 2:
        ratio = ours["mpc"] / ours["rnn_mpc"]
        keys = ("mpc/paper", "rnn_mpc/paper") if literal else ("mpc", "rnn_mpc")
        by_seed = [{e["seed"]: float(e["metrics"]["iae"]) for e in res[p]["episodes"]} for p in keys]
        diff = np.array([by_seed[0][k] - by_seed[1][k] for k in by_seed[0] if k in by_seed[1]])
        verdict = ("RNN-DE-MPC has the lower IAE, as in the paper" if ratio > 1 else
                   "RNN-DE-MPC does **not** have the lower IAE here, unlike the paper")
        rows.append(f"IAE ratio conventional / RNN-based MPC: paper {fmt(paper_ratio)}, ours {fmt(ratio)}: "
                    f"{verdict}. Our IAE is {fmt(ours['rnn_mpc'] / PAPER_TABLE4['rnn_mpc'])} times the paper's "
                    f"for RNN-DE-MPC and {fmt(ours['mpc'] / PAPER_TABLE4['mpc'])} times for the conventional MPC. "
                    "The paper reports one run without seeds or plant details; our plant effects are stated in "
                    "[Physics and disturbances](environment/physics.md#the-plant-is-not-the-nominal-model) "
                    "and the run's settings.")
        if len(diff) > 1:
            t975 = T975[max(k for k in T975 if k <= len(diff) - 1)]  # conservative between table entries
            half = t975 * diff.std(ddof=1) / np.sqrt(len(diff))
            rows.append("")
            rows.append(f"Paired over the {len(diff)} seeds (same disturbances), IAE(MPC) - IAE(RNN-DE-MPC) = "
                        f"{fmt(diff.mean())} ± {fmt(half)} (95 % confidence interval, Student t): "
                        + ("the difference is significant at this number of seeds." if abs(diff.mean()) > half
                           else "not significant at this number of seeds (more with `--seeds`)."))
    pid_key = "pid/paper" if literal else "pid"
    if pid_key in res and ours:
        pid = float(res[pid_key]["summary"]["iae"]["mean"])
        name = {p: label(f"{p}/paper" if literal else p) for p in ours}
        worse = [name[p] for p, v in ours.items() if v >= pid]
        better = [name[p] for p, v in ours.items() if v < pid]
        parts = [f"lower than {' and '.join(worse)}"] if worse else []
        parts += [f"higher than {' and '.join(better)}"] if better else []
        rows += ["", f"The PID reference has IAE {mean_std(res[pid_key], 'iae')}: {'; '.join(parts)}."]
    return rows


def sweep_section(data: dict, t: Target) -> list[str]:
    s = data["settings"]
    out = ["## 5. Model mismatch sweep", "",
           f"Scenario `{s['scenario']}` with the plant effects `PlantEffects.paper().scaled(k)`, k in "
           f"{', '.join(fmt(k) for k in s['scales'])} (k = 0: the plant is the nominal model, so the "
           f"conventional MPC's model is exact; k = 1: the paper preset), seeds {seed_text(data['seeds'])}. "
           f"IAE of eq. 48, mean ± std over seeds.", "", iae_table(data, head="effects scale k"), ""]
    img = t.figure("sweep_iae.png", "sweep_iae.png", "IAE vs plant effects scale")
    out += [img, ""] if img else []
    return out + [f"Episodes took {data['wall_s']:.0f} s in all.", ""]


def generalize_section(data: dict, t: Target) -> list[str]:
    rows = [f"| {c['label']} | `{c['scenario']}` | {_overrides(c['overrides'])} |" for c in data["cases"]]
    out = ["## 6. Generalization", "",
           "Scenarios the RNN (trained on PID flights to random step references) and PPO (trained on the paper "
           f"scenario with 5 quads) were not made for; the paper scenario is the reference. Seeds "
           f"{seed_text(data['seeds'])}, IAE mean ± std; `n/a` = the controller cannot fly that case (reason "
           "below the table).", "", "| case | scenario | overrides |", "|---|---|---|", *rows, "",
           iae_table(data, head="case"), ""]
    img = t.figure("generalize_iae.png", "generalize_iae.png", "IAE per generalization case")
    out += [img, ""] if img else []
    return out + [f"Episodes took {data['wall_s']:.0f} s in all.", ""]


def tuning_section(stability: dict | None) -> list[str]:
    """Section 7: each tuned preset's study record (``agents/tuned``) and, when run, the stability check."""
    rows = []
    for p in (p for p in PRESETS.values() if p.tuned):
        path = TUNED_DIR / f"{file_stem(p.name)}.json"
        if not path.is_file():
            rows.append(f"| `{p.name}` | | | | | not run yet |")
            continue
        rec = json.loads(path.read_text())
        result = f"tuned (trial {rec['trial']})" if p.tuning.adopted else "kept"
        if "full_budget" in rec:  # a trained family: decided by its best trial retrained on the full budget
            fb = rec["full_budget"]
            result += (f" (trial {rec['trial']} retrained on {fb['steps']:,} agent-steps: IAE {fb['value']:.4f} "
                       f"against the shipped {fb['shipped_value']:.4f})")
        rows.append(f"| `{p.name}` | {rec['complete_trials']} | {seed_text(rec['seeds'])} | "
                    f"{rec['shipped_value']:.4f} | {rec['value']:.4f} | {100 * rec['violation_share']:.1f} % | "
                    f"{result} |")
    out = ["## 7. Tuning protocol", "",
           "Every controller of the tables above was tuned by `quad-formation tune` (Optuna TPE, trial 0 = the "
           "settings before tuning) with the same trial budget on the same tuning seeds, to the least mean IAE "
           "subject to Table 2 violations under 5 % of the rate samples; the best trial was adopted only where it "
           "beat trial 0 ([Tuning protocol](tuning.md)). IAE on the tuning seeds:", "",
           "| preset | trials | tuning seeds | IAE before | IAE best | violations (best) | result |",
           "|---|---|---|---|---|---|---|", *rows, "",
           "Rerun one preset's study: `quad-formation tune --policy mpc --trials 24 --seeds 100-119 --workers 2`, "
           "then copy `results/tune/mpc@paper_tuned.json` to `agents/tuned/mpc.json`.", ""]
    if stability is None:
        return out + [f"Stability check not run yet: `python scripts/tuning_stability.py --studies DIR1 DIR2 "
                      f"--out {STABILITY}`.", ""]
    seeds = stability["seeds"]
    out += [f"Stability: a second study of each preset from the same settings, on other tuning seeds and with "
            f"another sampler seed (`{stability['studies'][1]}`), both studies' tuned presets flown on the "
            f"evaluation seeds {seed_text(seeds)}; the protocol is *stable* for a preset when the paired difference "
            "of their IAE holds 0 in its 95 % t interval (a stricter test than comparing the move with the "
            "half-width of the row's interval in tables 1a/1b).", "",
            "| preset | IAE, study 1's result | IAE, study 2's result | move | study 1 - study 2 [95 % CI] | stable |",
            "|---|---|---|---|---|---|"]
    for name, d in stability["presets"].items():
        iae = [np.mean([d["per_seed"][k]["iae"][str(s)] for s in seeds]) for k in ("study 1", "study 2")]
        diff = d["difference"]
        out.append(f"| `{name}` | {iae[0]:.4f} | {iae[1]:.4f} | {100 * abs(iae[1] / iae[0] - 1):.1f} % | "
                   f"{diff['mean']:+.4f} ± {diff['half_width']:.4f} | "
                   f"{'yes' if diff['stable'] else 'no'} |")
    return out + ["", f"`{stability.get('command', 'python scripts/tuning_stability.py')}`", ""]


def rl_benchmark_section(folder: Path | None, t: Target) -> list[str]:
    """Section 8: the RL benchmark's table (``benchmark.json``), budgets, wall time and figures."""
    out = ["## 8. RL benchmark", ""]
    data = _load_file(folder / "benchmark.json") if folder is not None else None
    if data is None:
        return out + [f"Not run yet: `{RL_COMMAND}` (about 1.5 h on 2 idle cores).", ""]
    budgets = ", ".join(f"{k.split('@')[0]} {v:,}" for k, v in data["budgets"].items())
    cpu = [r["cpu_seconds"] for r in data["rows"] if r.get("runs") and not r.get("reference")] or [math.nan]
    out += ["Every algorithm trains one policy shared by the quads ([Train RL](train-rl.md#rl-benchmark)) for its "
            f"file's budget ({budgets} agent-steps per run): an equal training-CPU budget converted to agent-steps "
            "with throughputs measured under load, so on a quieter machine the runs use less, and not equally "
            f"(the CPU-s column: {min(cpu):.0f} to {max(cpu):.0f} CPU-s per run here; the lower panel of the curves "
            "compares the algorithms at equal CPU).", "", (folder / "benchmark.md").read_text().strip(), ""]
    for name, alt in (("curves.png", "learning curves"), ("profiles.png", "performance profiles")):
        img = t.figure(name, f"rl_benchmark_{name}", f"RL benchmark: {alt}")
        out += [img, ""] if img else []
    runs = data.get("invocations") or []
    if runs:
        out += ["| invocation started (UTC) | wall time [s] | trained | resumed | reused | finished | git commit |",
                "|---|---|---|---|---|---|---|"]
        out += [f"| {e['started']} | {e['wall_s']:.0f} | {e['trained']} | {e['resumed']} | {e['reused']} | "
                f"{'yes' if e['finished'] else 'no (killed)'} | {e['git_commit']} |" for e in runs]
        notes = [f"{e['started']}: {e['note']}." for e in runs if e.get("note")]
        out += ["", f"The benchmark's wall time above is the sum of this table's (the time between invocations is "
                f"not counted). {' '.join(notes)}".rstrip()]
    return out + ["", f"`{(data.get('command') or RL_COMMAND).replace(f'{ROOT}/', '')}`", ""]


def _rel(path: Path) -> str:
    try:
        return path.resolve().relative_to(ROOT).as_posix()
    except ValueError:
        return str(path)


def _overrides(ov: dict) -> str:
    return ", ".join(f"`{k}={_short(v)}`" for k, v in ov.items()) or "none"


def _short(v) -> str:
    if isinstance(v, dict) and v.get("type") == "PlantEffects":
        return "PlantEffects(" + ", ".join(f"{k}={v[k]}" for k in v if k != "type") + ")"
    return json.dumps(v)


def provenance(runs: dict[str, dict | None]) -> list[str]:
    out = ["## Reproducing", "", "The exact commands of the runs on this page (each recorded it in its JSON; run "
           "from the repository root, `nice -n 10` recommended on a shared machine), then "
           "`python scripts/make_results.py` rebuilds the page; "
           "`nice -n 10 python scripts/make_results.py --run --no-resume` does all of it.", "", "```"]
    for kind, data in runs.items():
        cmd = command(kind) if data is None else (data.get("command_line") or
                                                   data.get("settings", {}).get("command_line", command(kind)))
        out.append(cmd.replace(f"{ROOT}/", "") + ("   # not run yet" if data is None else ""))
    out += ["```", "", "| run | seeds | wall time [s] | 1-min load (start / end) | git commit | started as |",
            "|---|---|---|---|---|---|"]
    for kind, data in runs.items():
        if data is None:
            continue
        env = data["environment"]
        commit = env["git_commit"] + (f" + uncommitted {', '.join(env['git_modified'])}"
                                      if env.get("git_modified") else "")
        wall = data["settings"].get("command_wall_s", data["wall_s"]) if "settings" in data else data["wall_s"]
        load = f"{env.get('load_average_1min') or 0:.1f} / {env.get('load_average_1min_end') or 0:.1f}"
        out.append(f"| {kind} | {seed_text(data['seeds'])} | {wall:.0f} | {load} | {commit} | `{env['command']}` |")
    out.append("")
    env = next((d["environment"] for d in runs.values() if d is not None), None)
    if env:
        out += ["| package | version |", "|---|---|", f"| python | {env['python']} |"]
        out += [f"| {k} | {v} |" for k, v in env["packages"].items()]
        out += ["", f"Machine: {env['platform']}, CPU {env['cpu_model']}, {env['cpu_count']} cores, shared with "
                "other jobs (the load column above; timings, ms / step included, scale with it).", ""]
    return out


def build(folders: dict[str, Path], doc: Path, figs: Path, stability: Path | None = None,
          rl_benchmark: Path | None = None) -> Path:
    """Write ``doc`` and the figures from the saved runs (``stability``: the JSON of section 7's check;
    ``rl_benchmark``: section 8's folder); returns ``doc``."""
    runs = {k: load(folders.get(k), k) for k in RUNS}
    made: list[str] = []
    rel = Path(os.path.relpath(figs.resolve(), doc.resolve().parent)).as_posix()
    now = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    lines = ["# Results", "",
             f"*Generated by `scripts/make_results.py` on {now} from the saved runs; do not edit by hand.*", "",
             "Controllers: " + ", ".join(f"`{p.name}` = {p.label}" for p in public_presets())
             + ". Metrics: [Evaluate and compare](evaluate.md) (`quad_formation_env/metrics.py`).", ""]
    sections = {"compare": compare_section, "compare_paper": paper_section, "rate_limits": rate_limit_section,
                "weight_sweep": weight_section, "sweep": sweep_section, "generalize": generalize_section}
    for kind, fn in sections.items():
        if runs[kind] is None:
            where = _rel(folders[kind]) if folders.get(kind) else RUNS[kind][0]
            lines += [f"## {TITLES[kind]}", "", f"Not run yet: `{command(kind)}` writes `{RUNS[kind][1]}` into "
                      f"`{where}`.", ""]
        else:
            lines += fn(runs[kind], Target(folders[kind], figs, rel, made, runs))
    lines += tuning_section(_load_file(stability)) if stability is not None else []
    lines += rl_benchmark_section(rl_benchmark, Target(rl_benchmark or ROOT, figs, rel, made))
    lines += provenance(runs)
    for old in figs.glob("*.png"):  # stale figures of this page only (others share the folder)
        if old.name.startswith(OWN_PREFIXES) and old.name not in made:
            old.unlink()
    doc.parent.mkdir(parents=True, exist_ok=True)
    doc.write_text("\n".join(lines).rstrip() + "\n")
    return doc


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", action="store_true", help="run every experiment of RUNS first (long)")
    parser.add_argument("--no-resume", action="store_true",
                        help="with --run: fly every episode again (after a code change; stored episodes are "
                             "keyed on settings, not on the code)")
    for kind, (folder, _, _) in RUNS.items():
        parser.add_argument(f"--{kind}", type=Path, default=ROOT / folder, metavar="DIR",
                            help=f"folder of {kind}.json (default: {folder})")
    parser.add_argument("--stability", type=Path, default=ROOT / STABILITY, metavar="JSON",
                        help=f"scripts/tuning_stability.py's --out (default: {STABILITY})")
    parser.add_argument("--rl-benchmark", type=Path, default=ROOT / RL_BENCHMARK, metavar="DIR",
                        help=f"quad-formation rl-benchmark's --out (default: {RL_BENCHMARK})")
    parser.add_argument("--doc", type=Path, default=ROOT / "docs/results.md", help="page to write")
    parser.add_argument("--figures", type=Path, default=ROOT / "docs/figures", help="figure folder of the page")
    args = parser.parse_args(argv)
    folders = {k: getattr(args, k) for k in RUNS}
    if args.run:
        from agents.cli import main as cli_main

        for kind, (_, _, argv) in RUNS.items():
            if argv is None:
                import sweep_mpc_weights

                code = sweep_mpc_weights.main(["--out", str(folders[kind])])
            else:
                code = cli_main([*argv, "--out", str(folders[kind]), *(["--no-resume"] if args.no_resume else [])])
            if code != 0:
                print(f"{kind} failed with exit code {code}", file=sys.stderr)
                return code
    doc = build(folders, args.doc, args.figures, args.stability, args.rl_benchmark)
    n_figs = sum(p.name.startswith(OWN_PREFIXES) for p in args.figures.glob("*.png"))
    print(f"wrote {doc} and {n_figs} figures in {args.figures}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

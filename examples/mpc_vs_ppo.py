"""The conventional MPC against the shipped PPO policy on the paper scenario, same disturbances.

    python examples/mpc_vs_ppo.py        # 2 seeds x 10 s; `quad-formation compare --seeds 0-9` is the full study
"""

from agents.lab.evaluation import evaluate

results = {name: evaluate(name, scenario="paper", seeds=[0, 1], overrides={"duration_s": 10.0}, record=False)
           for name in ("mpc", "ppo")}
for name, result in results.items():
    iae = result.summary["iae"]
    print(f"{name:>4}: IAE {iae['mean']:.3f} ± {iae['std']:.3f}, crashes {result.summary['crashes']['mean']:.0f}")

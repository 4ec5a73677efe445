"""Print a JSON digest of seeded results that must not depend on thread counts.

    OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 python tests/conformance/thread_digest.py

One SHA-256 per result: a short evaluation (serial) of each controller family that computes
with torch, numba or BLAS (PID, MPC, RNN-DE-MPC, PPO), its episode records and metrics without
the measured compute times; and the Gymnasium vector env with enough quads for its parallel
kernel (``threads.PARALLEL_MIN_QUADS``) under random actions. ``test_thread_invariance`` runs
it under two thread settings and compares; ``.ci/run`` does the same.
"""

from __future__ import annotations

import hashlib
import json
import sys

import numpy as np

CASES = {"pid": 3.0, "ppo": 3.0, "mpc": 1.0, "rnn_mpc": 1.0}
"""Policy -> episode duration [s]."""


def _sha(*arrays) -> str:
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(str((a.dtype, a.shape)).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def policy_digest(name: str, duration_s: float) -> str:
    from agents.lab.episodes import is_timing
    from agents.lab.evaluation import evaluate

    result = evaluate(name, seeds=[0, 1], overrides={"duration_s": duration_s})
    parts = []
    for e in result.episodes:
        r = e.record
        parts += [r.states, r.actions, r.rewards, r.ref_positions,
                  np.array([v for k, v in sorted(e.metrics.items()) if not is_timing(k)], dtype=np.float64)]
    return _sha(*parts)


def vector_digest(n_envs: int = 64, steps: int = 40) -> str:
    from quad_formation_env.vector_env import QuadFormationVectorEnv

    env = QuadFormationVectorEnv(n_envs, duration_s=5.0)
    obs, _ = env.reset(seed=11)
    rng = np.random.default_rng(0)
    parts = [obs]
    for _ in range(steps):
        obs, reward, terminated, truncated, _ = env.step(rng.uniform(-0.3, 0.3, env.action_space.shape))
        parts += [obs, reward, terminated, truncated]
    env.close()
    return _sha(*parts)


def main() -> int:
    import torch

    from quad_formation_env.threads import resolve_threads

    digests = {name: policy_digest(name, d) for name, d in CASES.items()}
    digests["vector_env"] = vector_digest()
    json.dump({"threads": {"torch": torch.get_num_threads(), "numba": resolve_threads(None)},
               "digests": digests}, sys.stdout, indent=1, sort_keys=True)
    print()
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Controllers for quad-formation: what acts (``agents``), what we do with them (``agents.lab``), the console
script (``agents.cli``).

``make_policy(spec, public_config, **kwargs)`` builds any controller: a preset of ``agents.presets.PRESETS``
(``pid``, ``pid/fast``, ``mpc``, ``mpc/fast``, ``rnn_mpc``, ``ppo``, ...), ``"package.module:attr"``, an
entry point of ``quad_formation.policies`` or ``"sb3:PATH.zip"``; ``make_env(spec, scenario, **overrides)``
builds the env that policy needs. Importing ``agents`` imports no controller module, torch or
stable-baselines3.
"""

from quad_formation_env import __version__  # one version for the distribution (pyproject reads it too)

from .base import Policy, PolicyBase
from .presets import PRESETS, PolicySpec, make_env, make_policy, policy_class, resolve

__all__ = ["PRESETS", "Policy", "PolicyBase", "PolicySpec", "__version__", "make_env", "make_policy", "policy_class",
           "resolve"]

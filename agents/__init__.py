"""Controllers for quad-formation: what acts (``agents``), what we do with them (``agents.lab``), the console
script (``agents.cli``).

``make_policy(name, public_config, **kwargs)`` builds any registered controller
(``POLICIES``: ``pid``, ``pid_translational``, ``mpc``, ``rnn_mpc``, ``ppo``); importing
``agents`` imports no controller module, torch or stable-baselines3.
"""

from quad_formation_env import __version__  # one version for the distribution (pyproject reads it too)

from .base import POLICIES, Policy, PolicyBase, make_policy, policy_class

__all__ = ["POLICIES", "Policy", "PolicyBase", "__version__", "make_policy", "policy_class"]

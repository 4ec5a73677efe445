"""quad-formation: multi-quadrotor leader-follower formation flight environment.

Public API::

    import quad_formation_env as qf
    env = qf.parallel_env(scenario="paper")       # PettingZoo ParallelEnv
    aec = qf.env(scenario="paper")                # PettingZoo AEC (parallel_to_aec + OrderEnforcingWrapper)
    gymnasium.make("QuadFormation-v0")            # one agent controls the whole team
    gymnasium.make("QuadTracking-v0")             # one quad tracking the paper's helix
    gymnasium.make("quad_formation_env:QuadFormation-v0")   # the same, without importing the package first

Importing the package registers the Gymnasium ids; it does not import matplotlib,
torch or stable-baselines3. ``infos[agent]`` holds numbers only: the reward terms under
``INFO_REWARD_KEYS`` (``reward_position`` ...), ``crash_reason`` as an int code whose name is
``CRASH_REASONS[code]``. ``python -m quad_formation_env layout`` prints the observation layout.
"""

from __future__ import annotations

from typing import Any

from .numba_cache import invalidate_stale_caches

invalidate_stale_caches()  # before any kernel module is imported (see numba_cache)

from .config import ANY_N_SCENARIOS, SCENARIOS, EnvConfig, PublicConfig, RewardWeights, make_config  # noqa: E402
from .parallel_env import QuadFormationParallelEnv  # noqa: E402
from .params import Disturbance, Limits, PlantEffects, QuadParams  # noqa: E402
from .rewards import CRASH_REASONS, INFO_REWARD_KEYS  # noqa: E402

__version__ = "0.3.0"

__all__ = [
    "ANY_N_SCENARIOS", "CRASH_REASONS", "INFO_REWARD_KEYS", "SCENARIOS",
    "Disturbance", "EnvConfig", "Limits", "PlantEffects", "PublicConfig", "QuadFormationParallelEnv",
    "QuadParams", "RewardWeights", "env", "make_config", "parallel_env", "raw_env",
]


def parallel_env(scenario: str = "paper", render_mode: str | None = None, **overrides: Any) -> QuadFormationParallelEnv:
    """Leader-follower formation flight of N quadrotors: the PettingZoo ``ParallelEnv``.

    ``parallel_env(scenario, **overrides)`` builds a ``QuadFormationParallelEnv`` for a named
    preset (``SCENARIOS``) with any ``EnvConfig`` field overridden. This docstring is the
    environment's specification.

    ## Description

    N quadrotors, each a translational and a rotational subsystem with bounded disturbances
    (the paper's eqs. 1-6, Table 1), fly a leader-follower formation: the leader tracks a
    reference trajectory (paper preset: the helix ``x = 5 cos(pi t/4)``, ``y = 5 sin(pi t/4)``,
    ``z = 0.5 t`` [m], 50 s), every follower keeps its offset to the leader (Remark 1).
    Rewards penalize tracking error, collisions (closer than ``D_safe``) and lost
    communication (farther than ``D_com``). The simulated plant adds aerodynamic drag, rotor
    gyroscopic coupling, steady wind and gusts, mass and inertia deviations and white noise
    (section 7.2) that the nominal model in ``env.public_config`` lacks. RK4 at
    ``physics_hz`` (100 Hz) with the action held over each control period (``control_hz``,
    the paper's 4 Hz).

    | | |
    |---|---|
    | Agents | ``quad_0 ... quad_{N-1}``; paper preset: N = 5, leader ``quad_2`` |
    | Action space | (4,) ``thrust_torque`` (default) or (3,) ``translational``, float32, physical units |
    | Observation space | ``Box(-1e6, 1e6, (32 + 3 H + 7 (N - 1),), float32)``: (69,) for the paper preset |
    | State space | ``Box(-1e6, 1e6, (15 N + 1,), float32)``: (76,) for the paper preset |
    | Episode | 200 control steps of 0.25 s (paper preset) |
    | Import | ``quad_formation_env.parallel_env("paper")`` |

    ## Agents

    ``env.possible_agents`` is ``["quad_0", ..., "quad_{N-1}"]``, fixed for the env;
    ``env.agents`` holds the live ones. The leader is ``config.formation.leader`` (``quad_2``
    in the paper's square). An agent that crashes is
    ``terminated`` on that step and then leaves ``env.agents`` and every returned dict.

    ## Action Space

    Physical units; the limits are hard (Table 2). Finite out-of-range values are clipped
    (``infos[a]["action_clipped"]``); NaN or +-inf raise ``ValueError`` naming the agent;
    a wrong shape or dtype raises ``ValueError``. ``action_space(a)`` returns the same object on
    every call.

    | ``action_mode`` | shape | entries | low | high |
    |---|---|---|---|---|
    | ``thrust_torque`` (default) | (4,) | ``[U1, U2, U3, U4]`` | ``[0, -50, -50, -10]`` | ``[60, 50, 50, 10]`` |
    | ``translational`` | (3,) | ``[U1, u_x, u_y]`` of eq. (1) | ``[0, -1, -1]`` | ``[60, 1, 1]`` |

    U1 is the total thrust [N]; U2, U3 the roll and pitch inputs (the torques are ``l U2``,
    ``l U3`` through the arm l); U4 the yaw torque [N m]; ``u_x``, ``u_y`` the horizontal
    components of the thrust direction (dimensionless).

    In ``translational`` mode a built-in attitude PD (``config.attitude_gains``) tracks the
    tilt that ``u_x``, ``u_y`` imply, with ``psi_r``, at the physics rate (the paper's outer
    loop alone; friendlier for RL). With ``normalized_actions=True`` every action space is
    ``Box(-1, 1, (A,), float32)`` and ``a_phys = mid + half * clip(a, -1, 1)``, as on the
    Gymnasium ids; clipping is reported the same way.

    ## Observation Space

    One flat float32 vector per agent, ``Box(-1e6, 1e6, (D,))`` with
    ``D = 32 + 3 H + 7 (N - 1)`` (``H = preview_steps``, 3): 69 for the paper preset, 41 for
    ``tracking``. ``env.layout`` names the slices (``env.layout.get(obs["quad_0"],
    "position_error")``; ``python -m quad_formation_env layout`` prints them for any setup).
    Entries are sanitized and clipped, so always finite and inside the space.

    | part | size | meaning [units] |
    |---|---|---|
    | ``state`` | 12 | own state ``[x, xdot, y, ydot, z, zdot, phi, phidot, theta, thetadot, psi, psidot]`` |
    | ``ref_position`` | 3 | own reference position r_i(k) [m] (Remark 1) |
    | ``ref_velocity``, ``ref_acceleration`` | 3 each | the trajectory's velocity [m/s] and acceleration [m/s^2] |
    | ``position_error`` | 3 | r_i(k) - p_i(k) [m] |
    | ``preview`` | 3 H | r_i(k+j) - p_i(k), j = 1..H [m] |
    | ``attitude_ref`` | 3 | (phi_r, theta_r, psi_r) from eq. (1) [rad] |
    | ``neighbor_rel_position`` | 3 (N-1) | p_r - p_i of every other quad in index order, 0 beyond D_com [m] |
    | ``neighbor_rel_velocity`` | 3 (N-1) | v_r - v_i of every other quad, 0 beyond D_com [m/s] |
    | ``neighbor_mask`` | N-1 | 1 if that quad is within D_com, else 0 |
    | ``leader_flag`` | 1 | 1 for the leader |
    | ``offset`` | 3 | formation offset from the leader [m] |
    | ``time_left`` | 1 | fraction of the scenario still to fly |

    ``env.state()`` is the global state for centralized critics, ``(15 N + 1,)`` float32:
    every quad's 12 states, every quad's reference position, the fraction of the scenario left.

    ## Rewards

    Per agent and control step, ``reward = -sum(weight * term)`` (so always <= 0), weights in
    ``config.rewards`` (``RewardWeights``); each weighted term is also in
    ``infos[a]["reward_<term>"]`` (``INFO_REWARD_KEYS``).

    | term | value | weight |
    |---|---|---|
    | position | ``‖r_i(k) - p_i(k)‖²``, r_i the agent's reference [m^2] | 1.0 |
    | velocity | ``‖v_traj(k) - v_i(k)‖²`` [m^2/s^2] | 0.05 |
    | attitude | ``‖eta_r(k) - eta_i(k)‖²``, eta_r from eq. (1) [rad^2] | 0.5 |
    | action_change | ``‖(a_i(k) - a_i(k-1)) * 2 / (high - low)‖²`` (a_i(-1): hover) | 0.01 |
    | collision | sum over quads closer than D_safe of ``1 + (D_safe - d)^2`` (eq. 8) | 100 |
    | communication | sum over graph neighbours farther than D_com of ``1 + (d - D_com)^2`` (eqs. 9, 16) | 10 |
    | violation | number of Table 2 state constraints broken (tilt, yaw, Euler rates) | 1.0 |
    | crash | 1 on the step the agent crashes | 100 |

    ## Infos

    ``infos[a]`` holds numbers and arrays only (torchrl, RLlib, SuperSuit and SB3 take it as
    is): ``reward_position`` ... ``reward_crash`` (float, each weighted term; they sum to the
    reward), ``applied_action`` ((4,) float64 ``[U1..U4]`` applied; the period mean in
    ``translational`` mode), ``action_clipped`` (bool), ``collisions``, ``comm_losses``,
    ``violations`` (int counts this step), ``crash_reason`` (int: 0 none, 1 non_finite, 2 tilt,
    3 out_of_arena, 4 contact; ``CRASH_REASONS[code]`` is the name), ``time_s`` (scenario time
    [s]) and ``ref_position``, ``path_position`` (trajectory point + offset), ``attitude_ref``
    ((3,) float64 each). ``reset`` returns the same keys with zero terms.

    ## Starting State

    At rest at ``config.formation.initial_positions_m`` (paper: [0,5,0], [10,5,0], [5,0,0],
    [0,-5,0], [10,-5,0] m) plus a seeded Gaussian spread of ``initial_position_std_m``
    (0.1 m), zero attitude and rates.

    ## Episode End

    - ``terminated`` (that agent only): a crash: ``|phi|`` or ``|theta|`` beyond
      ``limits.tilt_crash_rad`` (pi/2), a non-finite state or one beyond 1e5 (physics
      blow-up), leaving the arena cube ``|x|, |y|, |z| <= arena_half_size_m`` (500 m), or
      touching another quad when ``terminate_on_contact``. A crashed quad is frozen, still
      seen by the others but no longer counted in their collision and communication terms;
      once the leader is down, followers track the desired path ``p_traj + offset_i``.
    - ``truncated`` (every live agent): the scenario's end, ``duration_s`` (paper: 50 s = 200
      control steps).

    ## Arguments

    | argument | meaning |
    |---|---|
    | ``scenario`` | a preset of ``SCENARIOS`` (listed below) |
    | ``render_mode`` | None, ``"rgb_array"`` (``render()`` returns an (H, W, 3) uint8 frame) or ``"human"`` |
    | ``normalized_actions`` | True: ``Box(-1, 1)`` action spaces (default False) |
    | ``max_cycles`` | episode length in control steps (sets ``duration_s = max_cycles / control_hz``) |
    | ``config`` | a ready ``EnvConfig`` instead of a preset |
    | ``**overrides`` | any ``EnvConfig`` field (``make_config``), e.g. ``action_mode``, ``duration_s`` |

    Scenarios: ``paper``, ``paper_nominal`` (plant = nominal model), ``tracking`` (one quad),
    ``figure_eight``, ``waypoints``, ``line``, ``v``, ``grid`` (these three take any
    ``n_quads``). Frequent overrides: ``action_mode``, ``control_hz``, ``physics_hz``,
    ``duration_s``, ``d_safe_m``, ``d_com_m``, ``preview_steps``, ``effects``
    (``PlantEffects``), ``disturbance`` (``Disturbance``), ``rewards`` (``RewardWeights``),
    ``formation`` and ``trajectory`` (objects or names), ``n_quads``.

    Unknown keywords and values of the wrong type raise ``TypeError`` naming the valid ones,
    invalid values ``ValueError`` (a fixed formation given another ``n_quads``, a
    communication graph disconnected at the start unless ``allow_disconnected_start=True``).

    ## Version History

    - 0.2.0: flat numeric ``infos`` (``reward_<term>`` keys, int ``crash_reason``);
      ``normalized_actions=True``; unknown keywords and wrong types raise ``TypeError``;
      ``n_quads`` never reshapes a fixed formation; a communication graph disconnected at
      the start is a ``ValueError``.
    - 0.1.0: the environment (``quad_formation_v0``).
    """
    return QuadFormationParallelEnv(scenario, render_mode=render_mode, **overrides)


def raw_env(scenario: str = "paper", render_mode: str | None = None, **overrides: Any):
    """The AEC view without wrappers (``parallel_to_aec_wrapper`` over ``parallel_env``)."""
    from pettingzoo.utils.conversions import parallel_to_aec_wrapper

    return parallel_to_aec_wrapper(parallel_env(scenario, render_mode=render_mode, **overrides))


def env(scenario: str = "paper", render_mode: str | None = None, **overrides: Any):
    """The AEC view with PettingZoo's usual ``OrderEnforcingWrapper`` (what ``parallel_to_aec`` builds).

    Out-of-range actions are clipped and reported by the env itself, so no clipping wrapper is added."""
    from pettingzoo.utils.wrappers import OrderEnforcingWrapper

    return OrderEnforcingWrapper(raw_env(scenario, render_mode=render_mode, **overrides))


def _register() -> None:
    import gymnasium

    for env_id, cls, scenario in (
        ("QuadFormation-v0", "QuadFormationTeamEnv", "paper"),
        ("QuadTracking-v0", "QuadTrackingEnv", "tracking"),
    ):
        if env_id not in gymnasium.registry:
            gymnasium.register(
                id=env_id,
                entry_point=f"quad_formation_env.gym_envs:{cls}",
                vector_entry_point="quad_formation_env.vector_env:QuadFormationVectorEnv",
                max_episode_steps=make_config(scenario).n_steps,
                kwargs={"scenario": scenario},
            )


_register()

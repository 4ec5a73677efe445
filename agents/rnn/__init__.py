"""The dynamical RNN of the paper (eqs. 19-21), its compiled predictor and the online update (eq. 27).

One network per subsystem (translational ``x^zeta`` or rotational ``x^eta``), six
dynamical neurons, one per state, in the layout ``[pos, vel, pos, vel, pos, vel]``::

    d/dt xh = A xh + B W1 Phi(xh) + B W2 Xi(xh) v,      y = C xh          (19), (20)
    phi(s) = m1 / (1 + exp(-delta1 s)),  xi(s) = m2 / (1 + exp(-delta2 s)) + kappa   (21)

with ``m1 = 0.5, m2 = 1.3, delta1 = delta2 = 0.1, kappa = 0.4``; ``A = diag(a)``,
``a_i = -(softplus(raw_i) + A_EPS_PER_S) < 0`` by construction; ``B = diag(b)``,
``b_i = exp(log_b_i) > 0``; ``W1`` 6x6; ``W2 = diag(w2)``.

Design choices the paper leaves open:

* **Input map and Xi coupling.** Eq. (17) asks for a system affine in its input.
  The rotational subsystem is (``v = [U2, U3, U4]``); the translational one is
  affine in the thrust vector, not in ``[U1, u_x, u_y]``, so the RNN input is the
  fixed map ``v = U1 [u_x, u_y, u_z]``, ``u_z = sqrt(1 - u_x^2 - u_y^2)`` (eq. 1).
  ``Xi`` (6x3) has ``xi(xh_i)`` where input ``j`` physically drives neuron ``i``:
  ``Xi[2j+1, j] = xi(xh_{2j+1})`` (each force / torque gates the velocity neuron
  of its own axis), zeros elsewhere. Position neurons get no input.
* **Frame and scaling.** Neither subsystem's dynamics depends on its outputs
  (translation invariance; the Euler-rate attitude model), so every rollout runs
  in a frame anchored at its initial outputs: ``xh = (x - anchor) / x_scale + o``,
  ``anchor = x0 * [1, 0, 1, 0, 1, 0]``. Velocities are scaled by their RMS in the
  training data, positions by ``velocity scale * 1 s``; inputs are centred and
  scaled, ``(v - mean) / std`` (centring decouples the thrust gain from the bias
  at hover); the stats are stored with the weights. ``o = OUTPUT_OFFSET = 60`` on the
  output neurons (zero on the velocity neurons) puts their sigmoids in saturation
  (``phi ~ m1``), so the W1 columns of the output neurons act as the bias that
  eq. (19) otherwise lacks (gravity; cancelling the ``m1 / 2`` offset of the
  velocity sigmoids), while the velocity neurons stay in the near-linear range.
* **Discretization.** Explicit midpoint rule (RK2) with ``n_substeps`` (default 1)
  steps over the control period ``T = 0.25 s``, ``v`` held. It is exact for the
  double integrator under a constant force, so inputs reach positions within one
  period, and costs half of RK4 inside the MPC.
* **Parametrization for training.** The torch module stores ``W1 = W1_UNIT *
  w1_raw`` and ``W2 = W2_UNIT * w2_raw``, units chosen so that raw entries of
  order one mean couplings of order one per second; the saved weights are the
  paper's ``A, B, W1, W2`` themselves.
* **Online update.** ``OnlineAdapter``: eq. (27) with ``C = I`` on the measured
  6-dim state and ``P`` from ``P A + A^T P = -I``, discretized per control step
  with a normalized, clipped rate (see its docstring).

Pieces: ``DynamicalRNN`` (torch, float64, for training; ``forward(x0 (B, 6),
u_seq (B, H, 3)) -> (B, H, 6)``), ``RNNWeights`` (plain numpy bundle) and
``rnn_rollout_np`` (numba kernel, vectorized over rollouts, for the MPC),
``FNNPredictor`` (the Fig. 9 feed-forward baseline with the same interface),
``OnlineAdapter``. Training, evaluation and weights I/O live in
``agents.lab.rnn_training``; the weights files are ``agents.weights_io``.

Shapes: states ``(..., 6)`` in physical units [m, m/s] or [rad, rad/s]; inputs
``(..., 3)``: ``[U1 N, u_x, u_y]`` or ``[U2, U3, U4]`` N m.
"""

from __future__ import annotations

from .core import (
    A_EPS_PER_S,
    DELTA1,
    DELTA2,
    KAPPA,
    M1,
    M2,
    N_INPUTS,
    N_NEURONS,
    OUT_MASK,
    OUTPUT_OFFSET,
    POSITION_TIME_S,
    RATE_IDX,
    SUBSYSTEMS,
    W1_UNIT,
    W2_UNIT,
    XI_MASK,
    RNNWeights,
    check_subsystem,
    input_map_np,
    rnn_rollout_np,
)
from .modules import DynamicalRNN, FNNPredictor, SequenceModel
from .online import AdaptConfig, OnlineAdapter

__all__ = ["A_EPS_PER_S", "DELTA1", "DELTA2", "KAPPA", "M1", "M2", "N_INPUTS", "N_NEURONS", "OUT_MASK",
           "OUTPUT_OFFSET", "POSITION_TIME_S", "RATE_IDX", "SUBSYSTEMS", "W1_UNIT", "W2_UNIT", "XI_MASK",
           "RNNWeights", "check_subsystem", "input_map_np", "rnn_rollout_np", "DynamicalRNN", "FNNPredictor",
           "SequenceModel", "AdaptConfig", "OnlineAdapter"]

r"""Bias-augmented estimators: every vehicle also estimates its speed scale and gyro bias.

Real dead reckoning is biased: a robot that drives 8 % slower than commanded, or a
gyro that reads 0.003 rad/s too much, drifts in a way that the white noise Q of
eq. 2 cannot describe, and every filter built on that Q becomes overconfident
(MRCLAM Dataset 6: the cooperative filters' NEES is 5-55). The standard remedy in
dead-reckoning navigation is to estimate the biases as states. Here each vehicle's
state is

.. math::  z = (x, y, \theta, s, b)

with the *speed scale error* :math:`s` (the sensor reports :math:`1 + s` times the
true velocity) and the *gyro bias* :math:`b` (the sensor reports the true turn rate
plus :math:`b`), both random walks. The motion model (eq. 8 with corrected controls)
for a measured control :math:`(v_x, v_y, \omega)` over one step:

.. math::

    \Delta p = dt\,R(\theta)\,v / (1 + s), \qquad p^+ = p + \Delta p, \qquad
    \theta^+ = \theta + dt\,(\omega - b), \qquad s^+ = s + w_s, \quad b^+ = b + w_b,

with Jacobian :math:`A = I_5 + E`, :math:`E_{p\theta} = J\Delta p`,
:math:`E_{ps} = -\Delta p/(1+s)`, :math:`E_{\theta b} = -dt` (zero elsewhere), and
process noise :math:`dt^2 R(\theta)\,\mathrm{diag}(q_x, q_y) R(\theta)^T` on the position,
:math:`dt^2 q_\theta` on the heading (Q of eq. 2, per step, as in the other filters)
and :math:`\sigma_s^2 dt`, :math:`\sigma_b^2 dt` on the biases (``bias_rw``: densities).
Predictions run one step at a time (:func:`~estimators.bias_filter.vehicle_window`), so
a window split by events gives the same numbers as an unsplit one (results never depend
on the batch).

Three architectures, as for the pose-only filters:

``prediction_bias``
    Dead reckoning with the 5-state local filters (the biases are only observed
    through GPS fixes).
``cekf_bias``
    The centralized EKF over all 5N states (:class:`CentralizedBias`).
``alg2_bias``
    Algorithm 2 (:class:`Alg2Bias`): the SEKF holds all 5N states, the REKF of every
    vehicle carries the window's Jacobian with respect to its biases.

The filters live in :mod:`estimators.bias_filter` (the local filters, ``prediction_bias``),
:mod:`estimators.bias_centralized` and :mod:`estimators.bias_alg2`; this module names them.


With zero bias prior and zero random walks every filter here equals its pose-only
parent (``prediction``, ``cekf``, ``alg2``) up to round-off, and with two vehicles,
exact messages and an instantaneous exchange ``alg2_bias`` equals ``cekf_bias``
(tested).
"""

from .bias_alg2 import ALG2_BIAS_REPLY, ALG2_BIAS_UPLINK, Alg2Bias
from .bias_centralized import CentralizedBias
from .bias_filter import DEFAULT_BIAS_RW, DEFAULT_BIAS_STD, BiasAugmented, PredictionBias

__all__ = ["BiasAugmented", "PredictionBias", "CentralizedBias", "Alg2Bias", "ALG2_BIAS_UPLINK",
           "ALG2_BIAS_REPLY", "DEFAULT_BIAS_STD", "DEFAULT_BIAS_RW"]

ESTIMATORS = {"prediction_bias": PredictionBias, "cekf_bias": CentralizedBias,
              "alg2_bias": Alg2Bias}

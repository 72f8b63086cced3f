r"""The three transformation systems, written in one affine form.

Every formulation of this package is a second-order system

.. math::

    \tau \dot{v} = a_1 x_0 + a_2 - \beta x - D v + \gamma g + \kappa\, \tau \dot{g},
    \qquad \tau \dot{x} = v

whose coefficients :math:`\beta, \gamma, \kappa, a_1, a_2` are closed forms of time (through the
phase :math:`s`, the weighting :math:`w_g` and the forcing shape :math:`F(s)`). Each formulation
below gives them; they are affine in :math:`F`, which is what learning uses (the multiplier of
:math:`F` and the rest of the right-hand side are read off the same coefficients, so the learned
and the integrated system can never disagree).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


class Coefficients(NamedTuple):
    """Coefficients of the affine transformation system at a set of times, each (n, d)."""

    beta: Array  # stiffness on x
    gamma: Array  # gain on the goal g
    kappa: Array  # gain on the time-scaled goal velocity tau * dg/dt (eq 11)
    a_start: Array  # gain on the start x0
    a_const: Array  # constant term (the learned shape)


def original(s: Array, w_g: Array, F: Array, K: float, kv: float) -> Coefficients:
    r"""Original DMP (eq 1), forcing term fading with the phase, :math:`f(s) = s F(s)`.

    .. math::

        \tau \dot{v} = K(g - x) - D v + (g - x_0)\, s F(s)

    (eq 2 with the phase factor of Ijspeert et al. 2013 that makes the forcing vanish as
    :math:`s \to 0`, "enabling this way to continuously shift towards a purely goal-attracted
    system").
    """
    sF = s * F
    return Coefficients(
        beta=np.full_like(F, K), gamma=K + sF, kappa=np.zeros_like(F), a_start=-sF,
        a_const=np.zeros_like(F),
    )


def bio(s: Array, w_g: Array, F: Array, K: float, kv: float) -> Coefficients:
    r"""Bio-inspired DMP of Hoffmann et al. (eq 5), with :math:`f(s) = s F(s)`.

    .. math::

        \tau \dot{v} = s K\left(\frac{f(s)}{s} + x_0 - x\right) + (1 - s) K (g - x) - D v

    The shape attractor :math:`F(s) + x_0` does not scale with :math:`g - x_0`; the goal
    attractor takes over with weight :math:`1 - s` (Fig 2).
    """
    sK = s * K
    sK = np.broadcast_to(sK, F.shape)
    return Coefficients(
        beta=np.full_like(F, K), gamma=np.broadcast_to((1.0 - s) * K, F.shape),
        kappa=np.zeros_like(F), a_start=sK, a_const=sK * F,
    )


def decoupled(s: Array, w_g: Array, F: Array, K: float, kv: float) -> Coefficients:
    r"""Decoupled DMP (eq 7a) with the goal-velocity term (eq 11).

    .. math::

        \tau \dot{v} = (1 - w_g)(f_w + x_0 - x) + w_g\left[K (g - x) + K_v \tau\dot{g}\right]
        - D v

    with :math:`f_w = F(s)` (eq 8) and :math:`w_g` the weighting of eq 9 times the linear term
    of Fig 4. The goal velocity enters time-scaled, :math:`\tau \dot{g}`, the units of
    :math:`v`: with :math:`K_v = D` a goal moving at constant speed is followed without lag
    once :math:`w_g = 1`.
    """
    shape = 1.0 - w_g
    return Coefficients(
        beta=shape + w_g * K, gamma=w_g * K, kappa=w_g * kv, a_start=shape, a_const=shape * F,
    )


FORMULATIONS: dict[str, Callable[..., Coefficients]] = {
    "original": original,
    "bio": bio,
    "decoupled": decoupled,
}


def rhs_split(
    formulation: str, s: Array, w_g: Array, K: float, D: float, x: Array, v: Array, g: Array,
    x0: Array,
) -> tuple[Array, Array]:
    r"""Right-hand side of the demonstration's dynamics split as ``rest + multiplier * F``.

    With a static goal (:math:`\dot g = 0`), the right-hand side is affine in :math:`F`:
    ``rest`` is its value at :math:`F = 0` and ``multiplier`` its slope. Learning then solves
    ``multiplier * F = tau * v_dot - rest`` (eq 6 for ``bio``, eq 10 multiplied through by
    :math:`1 - w_g` for ``decoupled``).

    Parameters
    ----------
    formulation : str
        Key of :data:`FORMULATIONS`.
    s : ndarray, shape (n, 1)
    w_g : ndarray, shape (n, d)
    K, D : float
    x, v : ndarray, shape (n, d)
        Demonstrated position and time-scaled velocity :math:`v = \tau \dot{x}`.
    g, x0 : ndarray, shape (d,)
        Demonstrated goal and start.

    Returns
    -------
    rest, multiplier : ndarray, shape (n, d)
    """
    coefficients = FORMULATIONS[formulation]
    zeros = np.zeros_like(x)
    c0 = coefficients(s, w_g, zeros, K, 0.0)
    c1 = coefficients(s, w_g, np.ones_like(x), K, 0.0)

    rest = c0.a_start * x0 + c0.a_const - c0.beta * x - D * v + c0.gamma * g
    # the slope from the coefficients' differences, not rhs(c1) - rest: no cancellation
    # against rest (where 1 - w_g is 1e-9, that difference kept only a few digits of it)
    multiplier = (
        (c1.a_start - c0.a_start) * x0 + (c1.a_const - c0.a_const)
        - (c1.beta - c0.beta) * x + (c1.gamma - c0.gamma) * g
    )
    return rest, multiplier

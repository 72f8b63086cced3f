"""The blend between shape attractor and goal attractor (Fig 2, eq 9, Fig 4).

Three blends exist in this package, each with its weight of the goal attractor as a closed form
of time:

- bio-inspired DMP (eq 5): the goal attractor is weighted by :math:`1 - s`, the shape attractor
  by :math:`s`;
- decoupled DMP (eq 7, 9): the goal attractor is weighted by :math:`w_g(t)`, a normal CDF in
  normalised time multiplied by a linear term (Fig 4), the shape attractor by :math:`1 - w_g`.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import ndtr

#: Value of the linear term of Fig 4 at t = 0; it rises linearly to 1 at t = tau.
LINEAR_TERM_START = 0.9


def normal_cdf_weight(u: ArrayLike, mu: ArrayLike, sigma: ArrayLike) -> NDArray[np.float64]:
    r"""Weight of the goal attractor before the linear term (eq 9, Fig 3).

    .. math::

        w(u) = \frac{1}{2}\left[1 + \operatorname{erf}\left(\frac{u - \mu}{\sigma\sqrt{2}}
        \right)\right] = \Phi\left(\frac{u - \mu}{\sigma}\right)

    Parameters
    ----------
    u : array_like
        Normalised time :math:`t/\tau`.
    mu, sigma : array_like
        When (mu) and for how long (sigma) the shift from shape to goal happens, in normalised
        time. Broadcast against ``u`` (e.g. ``u[:, None]`` with per-dimension ``mu``).
    """
    u = np.asarray(u, dtype=float)
    return ndtr((u - np.asarray(mu, dtype=float)) / np.asarray(sigma, dtype=float))


def linear_term(u: ArrayLike) -> NDArray[np.float64]:
    r"""The linear term of Fig 4: 0.9 at u = 0, rising to 1 at u = 1, then 1.

    .. math::

        l(u) = \min\left(0.9 + 0.1\,u,\; 1\right)

    Multiplying eq 9 by it keeps :math:`1 - w_g > 0` for :math:`t < \tau`, so the shape attractor
    only fades out completely at the end of the demonstrated duration.
    """
    u = np.asarray(u, dtype=float)
    return np.minimum(LINEAR_TERM_START + (1.0 - LINEAR_TERM_START) * u, 1.0)


def goal_weight(
    u: ArrayLike, mu: ArrayLike, sigma: ArrayLike, linear: bool = True
) -> NDArray[np.float64]:
    r"""Weight :math:`w_g` of the goal attractor of the decoupled DMP (eq 9 × Fig 4).

    .. math::

        w_g(u) = l(u)\,\Phi\left(\frac{u - \mu}{\sigma}\right), \qquad u = t/\tau

    Parameters
    ----------
    u : array_like
        Normalised time :math:`t/\tau` (the paper's Fig 3 and 4 axis).
    mu, sigma : array_like
        Mean and standard deviation of the normal CDF in normalised time (paper: 0.7, 0.05).
        Broadcast against ``u``.
    linear : bool
        Multiply by the linear term of Fig 4 (True, as the decoupled DMP does) or not (Fig 3).

    Returns
    -------
    w_g : ndarray
        In [0, 1); the shape attractor is weighted by :math:`1 - w_g` (eq 7a).
    """
    weight = normal_cdf_weight(u, mu, sigma)
    if linear:
        weight = weight * linear_term(u)
    return weight


def bio_goal_weight(s: ArrayLike) -> NDArray[np.float64]:
    r"""Weight of the goal attractor of the bio-inspired DMP, :math:`1 - s` (eq 5, Fig 2).

    It passes the shape attractor's weight :math:`s` at :math:`s = 1/2`, that is at
    :math:`t = \tau \ln 2 / \alpha` (0.173 tau for alpha = 4).
    """
    return 1.0 - np.asarray(s, dtype=float)

"""Gaussian basis functions in phase space and the normalised forcing term (eq 2, 3, 8)."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dmp_handover.dmp.phase import phase

# Neighbouring Gaussians cross at half their height: exp(-h (dc/2)^2) = 1/2.
_CROSSING_HEIGHT = 0.5


@dataclass(frozen=True)
class GaussianBasis:
    r"""Gaussian basis functions of the phase, centres spread evenly in time (eq 3).

    .. math::

        \psi_i(s) = \exp\left(-h_i (s - c_i)^2\right)

    The centres are the phases of ``n_basis`` instants spread evenly over :math:`[0, \tau]`,
    :math:`c_i = e^{-\alpha t_i/\tau}` with :math:`t_i = i\,\tau/(N-1)`, so the basis covers the
    motion uniformly in time although the phase decays exponentially. Each width follows the
    spacing to the next centre, :math:`h_i = 4 \ln 2 / (c_{i+1} - c_i)^2`: neighbours cross at
    half height (the last width repeats the previous spacing).

    Parameters
    ----------
    n_basis : int
        Number of basis functions N, >= 1.
    alpha : float
        Decay rate of the canonical system (eq 4) that the centres follow.
    """

    n_basis: int
    alpha: float
    centres: NDArray[np.float64] = field(init=False, repr=False, compare=False)
    widths: NDArray[np.float64] = field(init=False, repr=False, compare=False)
    #: half-width (in centres) of the band outside which an activation is below e^-60 of the
    #: largest of its row; 0: no band (evaluate every basis function)
    band: int = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.n_basis == 1:
            centres = widths = np.ones(1)
        else:
            centres = phase(np.linspace(0.0, 1.0, self.n_basis), 1.0, self.alpha)
            spacing = np.abs(np.diff(centres))
            spacing = np.append(spacing, spacing[-1])
            widths = 4.0 * np.log(1.0 / _CROSSING_HEIGHT) / spacing**2
        object.__setattr__(self, "centres", centres)  # centres c_i, decreasing from 1
        object.__setattr__(self, "widths", widths)  # widths h_i
        object.__setattr__(self, "band", _band_half_width(centres, widths))

    def activations(self, s: ArrayLike) -> NDArray[np.float64]:
        """Basis activations :math:`\\psi_i(s)` (eq 3), shape (len(s), N)."""
        s = np.atleast_1d(np.asarray(s, dtype=float))
        return np.exp(-self.widths * (s[:, None] - self.centres) ** 2)

    def normalised(self, s: ArrayLike) -> NDArray[np.float64]:
        r"""Normalised activations :math:`\psi_i(s) / \sum_j \psi_j(s)`, shape (len(s), N).

        Rows sum to one. Far outside the centres every Gaussian underflows; the activations are
        computed relative to the largest one so that the nearest centre then takes the whole
        weight instead of dividing 0 by 0.
        """
        s = np.atleast_1d(np.asarray(s, dtype=float))
        if self.band and 2 * self.band + 1 < self.n_basis:
            return self._normalised_banded(s)
        exponent = s[:, None] - self.centres
        exponent *= exponent
        exponent *= -self.widths
        exponent -= exponent.max(axis=1, keepdims=True)
        # below e^-60 an activation is nothing next to the largest one (which is 1 here);
        # clipping avoids the slow underflow path of exp
        np.maximum(exponent, -60.0, out=exponent)
        psi = np.exp(exponent, out=exponent)
        psi /= psi.sum(axis=1, keepdims=True)
        return psi

    def _normalised_banded(self, s: NDArray[np.float64]) -> NDArray[np.float64]:
        """:meth:`normalised` evaluating only the ``2 band + 1`` functions around each phase's
        nearest centre; the others are below e^-60 of that one's activation
        (:func:`_band_half_width`) and are 0 here (a difference below 1e-25 of each row)."""
        n, width = self.n_basis, 2 * self.band + 1
        # the centres decrease: the index of the first centre below s, then the nearer one
        upper = n - np.searchsorted(self.centres[::-1], s, side="right")
        lower = np.clip(upper - 1, 0, n - 1)
        upper = np.clip(upper, 0, n - 1)
        nearest = np.where(
            np.abs(s - self.centres[lower]) <= np.abs(s - self.centres[upper]), lower, upper
        )
        first = np.clip(nearest - self.band, 0, n - width)
        columns = first[:, None] + np.arange(width)
        exponent = s[:, None] - self.centres[columns]
        exponent *= exponent
        exponent *= -self.widths[columns]
        # relative to the nearest centre's activation (reductions along a short axis are
        # slow in numpy: a gather and a matrix-vector product instead of max and sum)
        rows = np.arange(len(s))
        exponent -= exponent[rows, nearest - first][:, None]
        np.maximum(exponent, -60.0, out=exponent)
        psi = np.exp(exponent, out=exponent)
        psi /= (psi @ np.ones(width))[:, None]
        out = np.zeros((len(s), n))
        out.reshape(-1)[(rows[:, None] * n + columns).reshape(-1)] = psi.reshape(-1)
        return out


#: Bases with more functions than this are evaluated densely (the band is found in O(N^2)).
_MAX_BANDED_BASIS = 2000


def _band_half_width(centres: NDArray[np.float64], widths: NDArray[np.float64]) -> int:
    """Smallest b such that, for any phase, every function more than b centres from the
    nearest centre is below e^-60 of the nearest one's activation (so of the row's largest).

    The margin is largest at the boundaries of each centre's cell (the midpoints between
    neighbouring centres) and at the phase range's ends (s = 0 and 1, and the outer centres),
    where it is checked. 0 (no band) for one function or more than ``_MAX_BANDED_BASIS``.
    """
    n = len(centres)
    if n < 3 or n > _MAX_BANDED_BASIS:
        return 0
    midpoints = 0.5 * (centres[:-1] + centres[1:])
    # each candidate phase with its nearest centre: a cell's two boundaries and its centre
    s = np.concatenate([midpoints, midpoints, centres, [0.0, 1.0]])
    nearest = np.concatenate([np.arange(n - 1), np.arange(1, n), np.arange(n), [n - 1, 0]])
    exponent = -widths * (s[:, None] - centres) ** 2
    reference = exponent[np.arange(len(s)), nearest]
    significant = exponent > reference[:, None] - 60.0
    distance = np.abs(np.arange(n) - nearest[:, None])
    return int(np.max(np.where(significant, distance, 0)))


@lru_cache(maxsize=64)
def gaussian_basis(n_basis: int, alpha: float) -> GaussianBasis:
    """The :class:`GaussianBasis` of ``n_basis`` and ``alpha``, made once (its centres,
    widths and band are computed at construction) and read-only, so that it can be shared."""
    basis = GaussianBasis(n_basis, alpha)
    basis.centres.flags.writeable = False
    basis.widths.flags.writeable = False
    return basis


def forcing_shape(
    basis: GaussianBasis, weights: NDArray[np.float64], s: ArrayLike
) -> NDArray[np.float64]:
    r"""The normalised weighted sum of basis functions (eq 2, eq 8).

    .. math::

        F(s) = \frac{\sum_{i=1}^N \psi_i(s) w_i}{\sum_{i=1}^N \psi_i(s)}

    The original and bio-inspired DMP use :math:`f(s) = s F(s)`, which fades with the phase;
    the decoupled DMP uses :math:`f_w(s) = F(s)` directly (eq 8), its fading being done by the
    weighting :math:`1 - w_g` instead.

    Parameters
    ----------
    basis : GaussianBasis
        The basis functions.
    weights : ndarray, shape (d, N)
        One row of weights per dimension.
    s : array_like, shape (n,)
        Phase values.

    Returns
    -------
    F : ndarray, shape (n, d)
    """
    return basis.normalised(s) @ np.asarray(weights, dtype=float).T

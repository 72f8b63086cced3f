"""Learning from one demonstration: derivatives of the samples and the forcing-term fit."""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from numpy.typing import NDArray
from scipy.fft import irfft, next_fast_len, rfft
from scipy.interpolate import CubicSpline
from scipy.linalg.lapack import dposv

from dmp_handover.dmp.basis import GaussianBasis

Array = NDArray[np.float64]

#: Half-window of the Savitzky-Golay differentiator, seconds (see demonstration_derivatives).
DEFAULT_DERIVATIVE_WINDOW_S = 0.04
DEFAULT_POLYORDER = 3
# Relative tolerance under which sample intervals count as uniform.
_UNIFORM_RTOL = 1e-6


def uniform_resample(t: Array, y: Array) -> tuple[Array, Array]:
    """Resample a demonstration onto a uniform grid at its median sample interval.

    Uniformly sampled input is returned unchanged. Otherwise (mocap jitter, dropped samples) a
    cubic spline through the samples is evaluated on ``t[0] + k * dt`` up to ``t[-1]``.

    Parameters
    ----------
    t : ndarray, shape (T,)
        Strictly increasing times (s).
    y : ndarray, shape (T, d)

    Returns
    -------
    t_uniform : ndarray, shape (M,)
    y_uniform : ndarray, shape (M, d)
    """
    dt = np.diff(t)
    shortest, longest = float(dt.min()), float(dt.max())
    if longest - shortest <= _UNIFORM_RTOL * shortest:  # implies the test below: no median
        return t, y
    step = float(np.median(dt))
    if np.all(np.abs(dt - step) <= _UNIFORM_RTOL * step):
        return t, y
    count = round((t[-1] - t[0]) / step) + 1
    t_uniform = np.linspace(t[0], t[-1], count)
    return t_uniform, CubicSpline(t, y, axis=0)(t_uniform)


def demonstration_derivatives(
    t: Array,
    y: Array,
    window_s: float = DEFAULT_DERIVATIVE_WINDOW_S,
    polyorder: int = DEFAULT_POLYORDER,
) -> tuple[Array, Array, Array, Array]:
    r"""Position, velocity and acceleration of a demonstration, robust to mocap noise.

    Method: a Savitzky-Golay differentiator (Savitzky & Golay 1964), i.e. a least-squares fit
    of a polynomial of degree ``polyorder`` over a sliding window of :math:`\pm` ``window_s``,
    whose value and derivatives at the window's centre give :math:`x, \dot x, \ddot x`. Why:

    - it is a smoothing differentiator with a known, local bias (zero for polynomials up to
      ``polyorder``) and a noise gain that falls with the window length: twice-differentiating
      raw 100 Hz mocap with sub-millimetre noise by finite differences amplifies the noise by
      :math:`1/\Delta t^2 = 10^4`, which a 80 ms window reduces by orders of magnitude while
      the bias on a human reach (about 1 s long, so its 4th derivative is small) stays well
      under a per cent of the peak acceleration;
    - non-uniform sampling and short gaps are handled first by a cubic spline onto a uniform
      grid at the median interval (:func:`uniform_resample`): the spline interpolates, it
      does not smooth, so the filter still sees the data;
    - it is a few vectorised convolutions, cheap enough to relearn on line.

    Near the ends the polynomial of the first/last window is used (as scipy's
    ``savgol_filter(mode="interp")``, with the operators cached per window).

    Parameters
    ----------
    t : ndarray, shape (T,)
        Strictly increasing sample times (s).
    y : ndarray, shape (T, d)
        Samples.
    window_s : float
        Half-length of the fitting window, seconds. The window holds at least
        ``polyorder + 2`` samples (rounded up to odd) and at most all of them.
    polyorder : int
        Degree of the local polynomial.

    Returns
    -------
    t_u, x, xd, xdd : ndarray
        Uniform sample times (M,), and position, velocity, acceleration (M, d).
    """
    t_u, y_u = uniform_resample(t, y)
    count = len(t_u)
    dt = (t_u[-1] - t_u[0]) / (count - 1)
    window = 2 * round(window_s / dt) + 1
    minimum = polyorder + 2 + (polyorder + 2 + 1) % 2
    window = max(window, minimum)
    if window > count:
        window = count if count % 2 else count - 1
    order = min(polyorder, window - 1)
    _, left, right = _savgol_operators(window, order)
    half = window // 2
    # interior: a correlation with each derivative's coefficients, by FFT (a third of the
    # time of three direct correlations of 80-sample windows; the same to 1e-15)
    size = next_fast_len(count + window - 1, real=True)
    spectrum = rfft(y_u, size, axis=0)
    out = irfft(_savgol_spectra(window, order, size)[:, :, None] * spectrum, size, axis=1)
    out = out[:, half : half + count]
    # edges: the polynomial of the first / last window, evaluated at the edge samples
    out[:, :half] = (left.reshape(-1, window) @ y_u[:window]).reshape(3, half, -1)
    out[:, count - half :] = (right.reshape(-1, window) @ y_u[count - window :]).reshape(
        3, half, -1
    )
    out[1] /= dt
    out[2] /= dt * dt
    return t_u, out[0], out[1], out[2]


@lru_cache(maxsize=32)
def _savgol_spectra(window: int, order: int, size: int) -> Array:
    """Spectra (3, size // 2 + 1) of the interior Savitzky-Golay correlations (reversed
    coefficients: a correlation is a convolution with the reversed kernel)."""
    interior, _, _ = _savgol_operators(window, order)
    return rfft(interior[:, ::-1], size, axis=1)


@lru_cache(maxsize=32)
def _savgol_operators(window: int, order: int) -> tuple[Array, Array, Array]:
    """Savitzky-Golay operators at unit spacing for derivatives 0, 1, 2.

    Returns the interior coefficients (3, window) applied to a centred window, and the edge
    operators (3, window // 2, window) for the first and last half-windows.
    """
    half = window // 2
    positions = np.arange(-half, half + 1, dtype=float)
    vandermonde = positions[:, None] ** np.arange(order + 1)
    coefficients = np.linalg.pinv(vandermonde)  # polynomial coefficients from samples

    def evaluate(points: Array) -> Array:
        ops = np.zeros((3, len(points), window))
        for k in range(order + 1):
            ops[0] += np.outer(points**k, coefficients[k])
            if k >= 1:
                ops[1] += k * np.outer(points ** (k - 1), coefficients[k])
            if k >= 2:
                ops[2] += k * (k - 1) * np.outer(points ** (k - 2), coefficients[k])
        return ops

    interior = evaluate(np.zeros(1))[:, 0, :]
    left = evaluate(positions[:half])
    right = evaluate(positions[half + 1 :])
    return interior, left, right


def fit_forcing_weights(
    basis: GaussianBasis, s: Array, multiplier: Array, target: Array,
    regularization: float = 1e-10,
) -> Array:
    r"""Least-squares weights of the forcing shape, one dimension at a time.

    Solves, for each dimension :math:`j`,

    .. math::

        \min_{w_j} \sum_k \left(m_{kj}\, \phi(s_k)^\top w_j - b_{kj}\right)^2
        + \lambda \lVert w_j \rVert^2

    with :math:`\phi` the normalised basis (eq 2, 8), :math:`m` the multiplier of the forcing
    shape in the transformation system and :math:`b` the rest of the demonstrated dynamics.
    For the decoupled DMP :math:`m = 1 - w_g`: this is eq 10 multiplied through by
    :math:`1 - w_g` instead of divided by it. Dividing (eq 10 as written) turns every sample
    near the end, where :math:`1 - w_g \approx 10^{-3}`, into a target amplified a
    thousandfold, noise included, although :math:`f_w` there has almost no effect on the
    motion; multiplying through weights each sample by its actual influence on the dynamics,
    is the same fit where the data determine :math:`f_w`, and never divides by zero. The tiny
    ridge :math:`\lambda` (relative to the Gram matrix's scale) only makes basis functions
    that no sample excites well defined (weight 0).

    Parameters
    ----------
    basis : GaussianBasis
    s : ndarray, shape (n,)
        Phase at the samples.
    multiplier, target : ndarray, shape (n, d)
    regularization : float
        Relative ridge :math:`\lambda / \operatorname{mean}\operatorname{diag}(A^\top A)`.

    Returns
    -------
    weights : ndarray, shape (d, N)
    """
    phi = basis.normalised(s)
    n_dims = target.shape[1]
    weights = np.empty((n_dims, basis.n_basis))
    for group, scales, common in _proportional_groups(multiplier):
        # m_j = c_j u for the dimensions of a group (the same weighting in every dimension,
        # or the original's (g - x0)_j s): one Gram of phi * u serves them all, since
        # (c^2 G + lambda c^2 tr/N) w = c A^T b  <=>  (G + lambda tr/N) w = A^T b / c
        design = phi * common[:, None]
        gram = design.T @ design  # a symmetric rank-k product: BLAS syrk
        ridge = regularization * (np.trace(gram) / basis.n_basis) + 1e-300
        gram.flat[:: basis.n_basis + 1] += ridge
        rhs = (design.T @ target[:, group]) / scales
        _, solution, info = dposv(gram, rhs, lower=0, overwrite_a=1, overwrite_b=1)
        if info != 0:  # a ridge-regularised Gram is positive definite: cannot happen
            raise np.linalg.LinAlgError(f"forcing weights: Cholesky solve failed (info={info})")
        weights[group] = solution.T
    return weights


def _proportional_groups(multiplier: Array) -> list[tuple[list[int], Array, Array]]:
    """Dimensions whose multipliers are proportional, as ``(dims, c, u)`` with
    ``multiplier[:, dims] = u c`` to 1e-12 of ``u``; a zero column gets its own group (u = 0)."""
    norms = np.abs(multiplier).max(axis=0)
    groups: list[tuple[list[int], Array, Array]] = []
    left = np.arange(multiplier.shape[1])
    while len(left):
        lead = left[np.argmax(norms[left])]
        u = multiplier[:, lead]
        if norms[lead] == 0.0:  # every remaining multiplier is 0: weights 0 (ridge only)
            groups.append((left.tolist(), np.ones(len(left)), u))
            break
        rest = multiplier[:, left]
        c = (u @ rest) / (u @ u)
        residual = np.abs(rest - u[:, None] * c).max(axis=0)
        member = (c != 0.0) & (residual <= 1e-12 * norms[lead])
        groups.append((left[member].tolist(), c[member], u))
        left = left[~member]
    return groups

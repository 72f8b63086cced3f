r"""Integration of the transformation systems: exact-affine RK4 steps, offline and online.

With the goal held over a step (zero-order hold: the latest observation, which keeps the
integration causal), every formulation is linear in the state :math:`z = (x, v)` and in the
inputs :math:`u = (g, \tau\dot g, x_0, 1)`:

.. math::

    \dot z = M(t) z + N(t) u, \qquad
    M = \frac{1}{\tau}\begin{pmatrix} 0 & 1 \\ -\beta & -D \end{pmatrix}, \quad
    N = \frac{1}{\tau}\begin{pmatrix} 0 & 0 & 0 & 0 \\ \gamma & \kappa & a_1 & a_2 \end{pmatrix}

so one classical Runge-Kutta step (4th order, coefficients evaluated in closed form at
:math:`t, t + h/2, t + h`) is an affine map :math:`z_{k+1} = \Phi_k z_k + \Gamma_k u_k`.
Those maps depend on time only; they are computed vectorised (for a rollout, or in chunks for
the online integrator at a fixed control period) and applied by a scalar kernel that both
:meth:`DMP.rollout` and :meth:`DMPIntegrator.step` share, so the two agree to round-off.

Accuracy (the convergence test in ``test/test_dmp_integration.py``): the global error is
:math:`O(h^4)`; for the handover DMPs (K up to 1000, tau about 1 s) it is below 1e-8 of the
amplitude at h = 1 ms and below 1e-4 at h = 10 ms (against an adaptive DOP853
reference at rtol 1e-12).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dmp_handover.dmp.formulations import Coefficients

Array = NDArray[np.float64]
CoefficientsAt = Callable[[Array], Coefficients]

# Online integrator: steps of one chunk of precomputed maps at a fixed period.
_MAX_CHUNK = 256


def rk4_maps(coefficients_at: CoefficientsAt, t: Array, h: Array, tau: float, D: float) -> Array:
    r"""Affine RK4 maps of the steps :math:`[t_k, t_k + h_k]`.

    Parameters
    ----------
    coefficients_at : callable
        ``coefficients_at(times (m,)) -> Coefficients`` of arrays (m, d).
    t, h : ndarray, shape (n,)
        Start and length of each step (s).
    tau, D : float
        Temporal scaling and damping.

    Returns
    -------
    maps : ndarray, shape (n, d, 2, 6)
        ``maps[k, j] = [Phi | Gamma]`` for dimension ``j``, columns acting on
        :math:`(x, v, g, \tau\dot g, x_0, 1)`.
    """
    n = len(t)
    times = np.concatenate([t, t + 0.5 * h, t + h])
    c = coefficients_at(times)
    n_dims = c.beta.shape[1]
    inv_tau = 1.0 / tau
    A = np.zeros((3 * n, n_dims, 2, 6))
    A[:, :, 0, 1] = inv_tau
    A[:, :, 1, 0] = -c.beta * inv_tau
    A[:, :, 1, 1] = -D * inv_tau
    A[:, :, 1, 2] = c.gamma * inv_tau
    A[:, :, 1, 3] = c.kappa * inv_tau
    A[:, :, 1, 4] = c.a_start * inv_tau
    A[:, :, 1, 5] = c.a_const * inv_tau
    A0, Ah, A1 = A[:n], A[n : 2 * n], A[2 * n :]
    hh = h[:, None, None, None]
    k1 = A0
    k2 = Ah + 0.5 * hh * (Ah[..., :2] @ k1)
    k3 = Ah + 0.5 * hh * (Ah[..., :2] @ k2)
    k4 = A1 + hh * (A1[..., :2] @ k3)
    maps = (hh / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    maps[..., 0, 0] += 1.0
    maps[..., 1, 1] += 1.0
    return maps


def kernel_rows(maps: Array, x0: Array, tau: float) -> list[list[list[float]]]:
    """Maps as nested lists ``rows[k][j]`` of 10 floats for the scalar kernel.

    The start :math:`x_0` is constant over a motion and folded into the constant column, and
    :math:`\\tau` into the goal-velocity column, so the kernel takes :math:`\\dot g` in m/s.
    Row layout: ``p00, p01, p10, p11, qg0, qgd0, c0, qg1, qgd1, c1``.
    """
    x0 = np.asarray(x0, dtype=float)
    row = np.empty((*maps.shape[:2], 10))
    row[..., 0] = maps[..., 0, 0]
    row[..., 1] = maps[..., 0, 1]
    row[..., 2] = maps[..., 1, 0]
    row[..., 3] = maps[..., 1, 1]
    for r, offset in ((0, 4), (1, 7)):
        row[..., offset] = maps[..., r, 2]
        row[..., offset + 1] = maps[..., r, 3] * tau
        row[..., offset + 2] = maps[..., r, 4] * x0 + maps[..., r, 5]
    return row.tolist()


def apply_row(
    row: Sequence[Sequence[float]], xs: list[float], vs: list[float], goal: Sequence[float],
    goal_velocity: Sequence[float],
) -> None:
    """Advance the state ``xs, vs`` (lists, in place) by one step of the kernel."""
    for j, (p00, p01, p10, p11, qg0, qd0, c0, qg1, qd1, c1) in enumerate(row):
        x = xs[j]
        v = vs[j]
        g = goal[j]
        gd = goal_velocity[j]
        xs[j] = p00 * x + p01 * v + qg0 * g + qd0 * gd + c0
        vs[j] = p10 * x + p11 * v + qg1 * g + qd1 * gd + c1


def backward_difference(t: Array, goal: Array) -> Array:
    """Causal goal velocity of sampled goals: backward differences, zero at the first sample."""
    velocity = np.zeros_like(goal)
    velocity[1:] = np.diff(goal, axis=0) / np.diff(t)[:, None]
    return velocity


def integrate(
    coefficients_at: CoefficientsAt, t: Array, x0: Array, goal: Array, goal_velocity: Array,
    tau: float, D: float,
) -> Array:
    """Positions on ``t`` from rest at ``x0``, the goal held over each step (rollout).

    Parameters
    ----------
    t : ndarray, shape (n,)
        Strictly increasing times starting at 0.
    x0 : ndarray, shape (d,)
    goal, goal_velocity : ndarray, shape (n, d)
        Goal and its velocity (m/s) at each time; step k uses sample k.

    Returns
    -------
    positions : ndarray, shape (n, d)
    """
    rows = kernel_rows(rk4_maps(coefficients_at, t[:-1], np.diff(t), tau, D), x0, tau)
    xs = [float(value) for value in x0]
    vs = [0.0] * len(xs)
    out = [list(xs)]
    goals = goal.tolist()
    velocities = goal_velocity.tolist()
    for k, row in enumerate(rows):
        apply_row(row, xs, vs, goals[k], velocities[k])
        out.append(list(xs))
    return np.asarray(out)


class DMPIntegrator:
    """Online integrator of a DMP for a control loop: one :meth:`step` per cycle.

    Created by :meth:`DMP.start`. Each :meth:`step` takes the latest goal (the moving hand) and
    optionally its velocity, and advances by ``dt``. At a fixed ``dt`` the affine step maps
    are precomputed in chunks (they depend on time only), so a step costs a few scalar
    multiply-adds per dimension and allocates only its (d,) result; its cost does not grow
    with elapsed time (the chunk is replaced, never extended). A ``dt`` that changes between
    calls is integrated exactly the same way, with maps computed for that step.

    Attributes
    ----------
    time : float
        Time since the motion started (s).
    """

    def __init__(
        self, coefficients_at: CoefficientsAt, weighting_at: Callable[[float], Array],
        phase_at: Callable[[float], float], tau: float, D: float, x0: Array, goal: Array,
    ) -> None:
        self._coefficients_at = coefficients_at
        self._weighting_at = weighting_at
        self._phase_at = phase_at
        self._tau = tau
        self._D = D
        self._x0 = np.array(x0, dtype=float)
        self._n_dims = len(self._x0)
        self._xs = self._x0.tolist()
        self._vs = [0.0] * self._n_dims
        self._goal = np.array(goal, dtype=float).tolist()
        self._zero_velocity = [0.0] * self._n_dims
        self._time_base = 0.0
        self._steps = 0  # steps at the current fixed dt since _time_base
        self._fixed_dt = math.nan
        self._chunk: list[list[list[float]]] = []
        self._chunk_start = 0

    # -- state ---------------------------------------------------------------------------
    @property
    def position(self) -> Array:
        """Current position x, shape (d,)."""
        return np.array(self._xs)

    @property
    def velocity(self) -> Array:
        """Current velocity dx/dt (units of x per second), shape (d,)."""
        return np.array(self._vs) / self._tau

    @property
    def time(self) -> float:
        """Time since the motion started (s)."""
        return self._time_base + self._steps * self._fixed_dt if self._steps else self._time_base

    @property
    def phase(self) -> float:
        """Phase s of the canonical system at :attr:`time` (eq 4)."""
        return self._phase_at(self.time)

    @property
    def weighting(self) -> Array:
        """Weight of the goal attractor at :attr:`time`, shape (d,) (eq 9 for decoupled)."""
        return self._weighting_at(self.time)

    @property
    def goal(self) -> Array:
        """The goal of the last step, shape (d,)."""
        return np.array(self._goal)

    # -- stepping ------------------------------------------------------------------------
    def _row(self, dt: float) -> list[list[float]]:
        if dt != self._fixed_dt:
            self._time_base = self.time
            self._steps = 0
            self._fixed_dt = dt
            self._chunk = []
            self._chunk_start = 0
        index = self._steps - self._chunk_start
        if index >= len(self._chunk):
            # grow from one step to _MAX_CHUNK while dt stays fixed: a jittery dt costs one
            # single-step map, a fixed dt amortises the vectorised computation
            size = min(_MAX_CHUNK, max(1, 2 * len(self._chunk)))
            k = self._steps + np.arange(size)
            t = self._time_base + k * dt
            maps = rk4_maps(self._coefficients_at, t, np.full(size, dt), self._tau, self._D)
            self._chunk = kernel_rows(maps, self._x0, self._tau)
            self._chunk_start = self._steps
            index = 0
        return self._chunk[index]

    def step(
        self, dt: float, goal: ArrayLike, goal_velocity: ArrayLike | None = None
    ) -> Array:
        """Advance by ``dt`` seconds towards ``goal``; return the new position (d,).

        Parameters
        ----------
        dt : float
            Step length (s), > 0.
        goal : array_like, shape (d,)
            The goal during this step (the latest observation of the partner's hand).
        goal_velocity : array_like, shape (d,), optional
            Goal velocity dg/dt in m/s (units of x per second) for the term of eq 11. None:
            backward difference of this goal and the previous step's goal.

        Raises
        ------
        ValueError
            If ``dt`` is not a positive finite number, or ``goal``/``goal_velocity`` are not
            finite with d entries.
        """
        if not (dt > 0.0 and dt < math.inf):
            raise ValueError(f"dt must be a positive finite number of seconds, got {dt!r}")
        g = _as_floats(goal, self._n_dims, "goal")
        if goal_velocity is None:
            previous = self._goal
            gd = [(g[j] - previous[j]) / dt for j in range(self._n_dims)]
        else:
            gd = _as_floats(goal_velocity, self._n_dims, "goal_velocity")
        row = self._row(dt)
        apply_row(row, self._xs, self._vs, g, gd)
        self._steps += 1
        self._goal = g
        return np.array(self._xs)


def _as_floats(values: ArrayLike, n_dims: int, name: str) -> list[float]:
    if isinstance(values, np.ndarray):
        items = values.reshape(-1).tolist()
    elif isinstance(values, int | float):
        items = [float(values)]
    else:
        items = [float(v) for v in values]
    if len(items) != n_dims:
        raise ValueError(f"{name} must have {n_dims} entries, got {len(items)}")
    for value in items:
        if not math.isfinite(value):
            raise ValueError(f"{name} must be finite, got {items}")
    return items

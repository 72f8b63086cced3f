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
Those maps depend on time only; they are computed vectorised (for a rollout, once per control
period for the online integrator's table, or in chunks past it) and applied by the same
arithmetic in both places: :meth:`DMP.rollout` as one banded forward substitution per dimension
(LAPACK), :meth:`DMPIntegrator.step` as a straight-line scalar kernel, so the two agree to
round-off.

Accuracy (the convergence test in ``test/test_dmp_integration.py``): the global error is
:math:`O(h^4)`; for the handover DMPs (K up to 1000, tau about 1 s) it is below 1e-8 of the
amplitude at h = 1 ms and below 1e-4 at h = 10 ms (against an adaptive DOP853
reference at rtol 1e-12).
"""

from __future__ import annotations

import copy
import functools
import math
from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg.lapack import dtbtrs

from dmp_handover.dmp.formulations import Coefficients

Array = NDArray[np.float64]
CoefficientsAt = Callable[[Array], Coefficients]

# Online integrator: the largest chunk of maps computed on the fly (past the table or at an
# irregular dt).
_MAX_CHUNK = 64
# ... and the first chunk after a change of tau (set_tau): one vectorised call costs about the
# same for 1 and for 16 steps
_SCALED_CHUNK = 16


#: Columns of a step map (one row per dimension): x' = p00 x + p01 v + qg0 g + qd0 dg/dt
#: + qx0 x0 + c0 and v' likewise with the second set.
ROW_WIDTH = 12


def rk4_maps(
    coefficients_at: CoefficientsAt, t: Array, h: Array, tau: float, D: float,
    stiffness: float = 1.0, resolution: float = math.inf,
) -> Array:
    r"""Affine RK4 maps of the steps :math:`[t_k, t_k + h_k]`.

    For :math:`\dot\xi = A(t)\xi` with :math:`\xi = (x, v, u)` and :math:`u` constant,
    RK4 gives :math:`\xi_{k+1} = P_k \xi_k` with
    :math:`K_1 = A_0`, :math:`K_2 = A_h (I + \tfrac{h}{2} K_1)`,
    :math:`K_3 = A_h (I + \tfrac{h}{2} K_2)`, :math:`K_4 = A_1 (I + h K_3)`,
    :math:`P = I + \tfrac{h}{6}(K_1 + 2K_2 + 2K_3 + K_4)`. Only the two state rows of
    :math:`A` are non-zero, so each product is two rows, computed elementwise.

    A step longer than :func:`max_substep` (RK4 leaves its stability region for
    :math:`h |\lambda| > 2.78`) is split into equal substeps whose maps are composed, so a coarse
    ``dt`` or a sparsely sampled ``t_eval`` stays stable and accurate.

    Parameters
    ----------
    coefficients_at : callable
        ``coefficients_at(times (m,)) -> Coefficients`` of arrays (m, d).
    t, h : ndarray, shape (n,)
        Start and length of each step (s).
    tau, D : float
        Temporal scaling and damping.
    stiffness : float
        The largest stiffness :math:`\beta` of the system over the steps (K for every
        formulation here; the decoupled DMP blends 1 and K): it sets the substep length.
    resolution : float
        Longest substep (s) that resolves the coefficients' variation in time (the basis
        functions' spacing, the weighting's sigma); see :meth:`DMP.time_resolution`.

    Returns
    -------
    rows : ndarray, shape (n, d, 12)
        Per step and dimension: ``p00, p01, p10, p11, qg0, qd0, qx0, c0, qg1, qd1, qx1, c1``
        acting on :math:`(x, v, g, \dot g, x_0, 1)`, with :math:`\dot g` in units of x per
        second (the :math:`\tau` of eq 11's time-scaled velocity is folded in).
    """
    h = np.asarray(h, dtype=float)
    t = np.asarray(t, dtype=float)
    longest = min(max_substep(max(stiffness, 1.0), tau, D), resolution)
    ratio = np.ceil(h / longest)
    most = float(np.max(ratio, initial=1.0))
    if not most <= MAX_SUBSTEPS:
        raise ValueError(
            f"a step of {float(np.max(h)):.3g} s needs {most:.3g} RK4 substeps for this DMP "
            f"(at most {MAX_SUBSTEPS}); use shorter steps"
        )
    counts = ratio.astype(np.int64)
    substeps = int(most)
    if substeps <= 1:
        r0, r1 = _rk4_rows(coefficients_at, t, h, tau, D)
    else:
        counts = np.maximum(counts, 1)
        sub_h = h / counts
        r0 = r1 = None
        for j in range(substeps):
            # substep j of every step (zero length, an identity map, past a step's count)
            length = np.where(j < counts, sub_h, 0.0)
            q0, q1 = _rk4_rows(coefficients_at, t + j * sub_h, length, tau, D)
            if r0 is None:
                r0, r1 = q0, q1
            else:  # compose: [q0; q1] applied after [r0; r1] (inputs unchanged)
                n0 = q0[..., :1] * r0 + q0[..., 1:2] * r1
                n1 = q1[..., :1] * r0 + q1[..., 1:2] * r1
                n0[..., 2:] += q0[..., 2:]
                n1[..., 2:] += q1[..., 2:]
                r0, r1 = n0, n1
    r0[..., 3] *= tau  # goal velocity column: tau * dg/dt enters eq 11
    r1[..., 3] *= tau
    return np.concatenate([r0[..., :2], r1[..., :2], r0[..., 2:], r1[..., 2:]], axis=-1)


#: Largest |lambda| h per RK4 substep: well inside RK4's stability limit (2.78), and accurate
#: (an undamped oscillator loses ~(h w)^5 / 120 of phase per step: 1e-5 at 0.25).
MAX_STEP_EIGENVALUE = 0.25
#: A step needing more substeps than this is refused (ValueError), not computed.
MAX_SUBSTEPS = 10_000


def max_substep(beta_max: float, tau: float, D: float) -> float:
    r"""Longest RK4 substep (s) for stiffness ``beta_max`` and damping ``D``.

    The eigenvalues of :math:`M` solve :math:`\tau^2\lambda^2 + D\tau\lambda + \beta = 0`, so
    :math:`|\lambda| \le (D + \sqrt{D^2 + 4\beta}) / (2\tau)`.
    """
    spectral_radius = (D + math.sqrt(D * D + 4.0 * beta_max)) / (2.0 * tau)
    return MAX_STEP_EIGENVALUE / spectral_radius


def _rk4_rows(
    coefficients_at: CoefficientsAt, t: Array, h: Array, tau: float, D: float
) -> tuple[Array, Array]:
    """The two state rows (x, v) of single RK4 steps, columns (x, v, g, tau dg/dt, x0, 1)."""
    n = len(t)
    # step k ends where step k + 1 starts (to round-off): then 2n + 1 evaluation times
    scale = 1e-12 * (1.0 + abs(float(t[-1])))
    contiguous = n > 1 and bool(np.all(np.abs(t[1:] - (t[:-1] + h[:-1])) <= scale))
    ends = t[-1:] + h[-1:] if contiguous else t + h
    c = coefficients_at(np.concatenate([t, t + 0.5 * h, ends]))
    inv_tau = 1.0 / tau
    # second state row of A at the three times: (-beta, -D, gamma, kappa, a1, a2) / tau
    second = np.stack(
        [-c.beta, np.broadcast_to(-D, c.beta.shape), c.gamma, c.kappa, c.a_start, c.a_const],
        axis=-1,
    ) * inv_tau
    b0, bh = second[:n], second[n : 2 * n]
    b1 = np.concatenate([b0[1:], second[2 * n :]]) if contiguous else second[2 * n :]
    hh = h[:, None, None]

    def times_m(beta_row: Array, r0: Array, r1: Array) -> tuple[Array, Array]:
        # [[0, 1/tau], [-beta/tau, -D/tau]] @ [r0; r1]
        return inv_tau * r1, beta_row[..., :1] * r0 + beta_row[..., 1:2] * r1

    first = np.zeros_like(b0)
    first[..., 1] = inv_tau  # first state row of A: dx/dt = v / tau
    k1 = (first, b0)
    m0, m1 = times_m(bh, *k1)
    k2 = (first + 0.5 * hh * m0, bh + 0.5 * hh * m1)
    m0, m1 = times_m(bh, *k2)
    k3 = (first + 0.5 * hh * m0, bh + 0.5 * hh * m1)
    m0, m1 = times_m(b1, *k3)
    k4 = (first + hh * m0, b1 + hh * m1)
    sixth = hh / 6.0
    r0 = sixth * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])
    r1 = sixth * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])
    r0[..., 0] += 1.0
    r1[..., 1] += 1.0
    return r0, r1


def backward_difference(t: Array, goal: Array) -> Array:
    """Causal goal velocity of sampled goals: backward differences, zero at the first sample."""
    velocity = np.zeros_like(goal)
    velocity[1:] = np.diff(goal, axis=0) / np.diff(t)[:, None]
    return velocity


def integrate(
    rows: Array, x0: Array, goal: Array, goal_velocity: Array, states: bool = False
) -> Array | tuple[Array, Array]:
    r"""Positions from rest at ``x0`` through the step maps ``rows`` (a rollout).

    The recursion :math:`z_{k+1} = \Phi_k z_k + \Gamma_k u_k` is one unit lower-triangular
    banded system per dimension (unknowns :math:`x_0, v_0, x_1, v_1, \ldots`, bandwidth 3),
    solved by LAPACK's banded forward substitution (``dtbtrs``): the same arithmetic as
    stepping, in compiled code.

    Parameters
    ----------
    rows : ndarray, shape (n - 1, d, 12)
        Step maps from :func:`rk4_maps`.
    x0 : ndarray, shape (d,)
    goal, goal_velocity : ndarray, shape (n, d)
        Goal and its velocity (m/s) at each time; step k uses sample k.
    states : bool
        Also return the velocity state :math:`v` (eq 1: :math:`\tau \dot x`) at each time.

    Returns
    -------
    positions : ndarray, shape (n, d)
    velocity_states : ndarray, shape (n, d)
        Only with ``states``: :math:`v`, what :class:`DMPIntegrator` carries between steps.
    """
    steps, n_dims, _ = rows.shape
    n = steps + 1
    g = goal[:-1]
    gd = goal_velocity[:-1]
    positions = np.empty((n, n_dims))
    velocity_states = np.empty((n, n_dims)) if states else None
    for j in range(n_dims):
        r = rows[:, j, :]
        band = np.zeros((4, 2 * n))
        band[0] = 1.0
        band[1, 1 : 2 * steps : 2] = -r[:, 1]  # v_k -> x_{k+1}
        band[2, 0 : 2 * steps : 2] = -r[:, 0]  # x_k -> x_{k+1}
        band[2, 1 : 2 * steps : 2] = -r[:, 3]  # v_k -> v_{k+1}
        band[3, 0 : 2 * steps : 2] = -r[:, 2]  # x_k -> v_{k+1}
        rhs = np.empty(2 * n)
        rhs[0] = x0[j]
        rhs[1] = 0.0
        rhs[2::2] = r[:, 4] * g[:, j] + r[:, 5] * gd[:, j] + r[:, 6] * x0[j] + r[:, 7]
        rhs[3::2] = r[:, 8] * g[:, j] + r[:, 9] * gd[:, j] + r[:, 10] * x0[j] + r[:, 11]
        solution, info = dtbtrs(band, rhs, uplo="L", diag="U")
        if info != 0:  # unit diagonal: cannot happen; keep LAPACK's word if it does
            raise FloatingPointError(f"banded forward substitution failed (info={info})")
        positions[:, j] = solution[0::2]
        if states:
            velocity_states[:, j] = solution[1::2]
    return (positions, velocity_states) if states else positions


class DMPIntegrator:
    """Online integrator of a DMP for a control loop: one :meth:`step` per cycle.

    Created by :meth:`DMP.start`. Each :meth:`step` takes the latest goal (the moving hand) and
    optionally its velocity, and advances by ``dt``. The affine step maps depend on time only:
    at a fixed ``dt`` they come from the DMP's precomputed table (:meth:`DMP.step_table`, its
    rows already plain floats), so a step costs a few scalar multiply-adds per dimension and
    allocates only its (d,) result, and its cost does not grow with elapsed time. A ``dt``
    that changes between calls, or a time past the table, is integrated the same way with
    maps computed for those steps (in growing chunks while ``dt`` stays fixed); once those
    maps no longer change (the phase and the weighting have settled), the last one is reused.
    """

    def __init__(
        self, coefficients_at: CoefficientsAt, weighting_at: Callable[[float], Array],
        phase_at: Callable[[float], float], tau: float, D: float, x0: Array, goal: Array,
        table_for: Callable[[float], list | None] | None = None, stiffness: float = 1.0,
        resolution: float = math.inf,
    ) -> None:
        self._coefficients_at = coefficients_at
        self._weighting_at = weighting_at
        self._phase_at = phase_at
        self._table_for = table_for
        self._tau = tau
        self._D = D
        self._stiffness = stiffness
        self._resolution = resolution
        self._x0 = np.array(x0, dtype=float).tolist()
        self._n_dims = len(self._x0)
        self._kernel = affine_step_kernel(self._n_dims)
        self._xs = list(self._x0)
        self._vs = [0.0] * self._n_dims
        self._goal = np.array(goal, dtype=float).tolist()
        self._last_dt = 0.0  # length of the previous step; 0 before the first
        self._time_base = 0.0
        self._steps = 0  # steps at the current fixed dt since _time_base
        self._fixed_dt = math.nan
        # maps of steps _rows_start ... _rows_start + len(_rows) - 1 at _fixed_dt: the table,
        # or a chunk computed on the fly; _settled: the map that no longer changes, or None
        self._rows: list[list[float]] = []
        self._rows_start = 0
        self._rows_end = 0
        self._settled: list[float] | None = None
        # temporal coupling (set_tau): the current tau, demonstration seconds per second
        # (tau / current tau), and real time minus demonstration time (0.0 while unchanged)
        self._tau_now = tau
        self._ratio = 1.0
        self._lag = 0.0

    # -- state ---------------------------------------------------------------------------
    @property
    def position(self) -> Array:
        """Current position x, shape (d,)."""
        return np.array(self._xs)

    @property
    def velocity(self) -> Array:
        """Current velocity dx/dt (units of x per second), shape (d,): v / tau (eq 1)."""
        return np.array(self._vs) / self._tau_now

    @property
    def time(self) -> float:
        """Time since the motion started (s)."""
        return self._demo_time() + self._lag

    def _demo_time(self) -> float:
        r"""Time in the demonstration's scale, :math:`\tau_0 u` (equal to :attr:`time` while
        tau is unchanged)."""
        return self._time_base + self._steps * self._fixed_dt if self._steps else self._time_base

    @property
    def normalised_time(self) -> float:
        r"""Normalised time :math:`u = \int_0^t dt' / \tau(t')` (``t / tau`` at constant tau)."""
        return self._demo_time() / self._tau

    @property
    def tau(self) -> float:
        """The current temporal scaling (s): the demonstration's until :meth:`set_tau`."""
        return self._tau_now

    @property
    def phase(self) -> float:
        """Phase s of the canonical system at :attr:`normalised_time` (eq 4)."""
        return self._phase_at(self._demo_time())

    @property
    def weighting(self) -> Array:
        """Weight of the goal attractor at :attr:`normalised_time`, shape (d,) (eq 9 for
        decoupled)."""
        return self._weighting_at(self._demo_time())

    def set_tau(self, tau: float) -> None:
        r"""Change the temporal scaling for the next steps (temporal coupling).

        The phase (eq 4) and the goal weighting (eq 9) are functions of the normalised time
        :math:`u`, and with a time-varying :math:`\tau(t)` the transformation system reads

        .. math::

            \tau(t)\,\dot x = v, \qquad
            \tau(t)\,\dot v = R\big(x, v, u, g, \tau(t)\dot g\big), \qquad
            \dot u = \frac{1}{\tau(t)}

        (eq 1, 4, 7, 11 with :math:`t/\tau` replaced by :math:`u`; at constant tau,
        :math:`u = t/\tau`). In the demonstration's time :math:`t' = \tau_0 u` this is the
        demonstration's own system, :math:`\tau_0\, dx/dt' = v`,
        :math:`\tau_0\, dv/dt' = R(x, v, t'/\tau_0, g, \tau_0\, dg/dt')`, because
        :math:`dt' = (\tau_0/\tau)\,dt` and :math:`\tau\dot g = \tau_0\, dg/dt'`. With tau
        held over a step (like the goal), a step of ``dt`` is a step of
        :math:`dt\,\tau_0/\tau` of the demonstration's system, taken with the same exact
        affine RK4 maps, and the goal velocity enters multiplied by :math:`\tau/\tau_0`. The
        state :math:`(x, v)` is continuous across a change; the velocity
        :math:`\dot x = v/\tau` changes by the factor :math:`\tau_{old}/\tau_{new}`, so a
        caller changes tau gradually (:class:`~dmp_handover.dmp.timing.TimingCoupler`).

        While tau equals the demonstration's, :meth:`step` takes its usual path with
        bit-identical results.

        Raises
        ------
        ValueError
            ``tau`` not positive and finite.
        """
        tau = float(tau)
        if not (tau > 0.0 and math.isfinite(tau)):
            raise ValueError(f"tau must be a positive finite number of seconds, got {tau!r}")
        self._tau_now = tau
        self._ratio = 1.0 if tau == self._tau else self._tau / tau

    @property
    def goal(self) -> Array:
        """The goal of the last step, shape (d,)."""
        return np.array(self._goal)

    # -- stepping ------------------------------------------------------------------------
    def _row_for(self, dt: float, first_chunk: int = 1) -> list[float]:
        """The step map for ``dt`` at the current time, when it is not in ``_rows``
        (``first_chunk``: maps computed at once after a change of ``dt``)."""
        if not 0.0 < dt < math.inf:
            raise ValueError(f"dt must be a positive finite number of seconds, got {dt!r}")
        if dt != self._fixed_dt:
            self._time_base = self._demo_time()
            self._steps = 0
            self._fixed_dt = dt
            self._settled = None
            table = (
                self._table_for(dt) if self._table_for and self._time_base == 0.0 else None
            )
            self._rows, self._rows_start = (table, 0) if table else ([], 0)
            self._rows_end = len(self._rows)
            if self._rows:
                return self._rows[0]
        if self._settled is not None:
            return self._settled
        # past the table, or an irregular dt: grow from one step to _MAX_CHUNK while dt
        # stays fixed (a jittery dt costs one single-step map)
        start = self._steps
        previous = self._rows
        size = min(_MAX_CHUNK, max(first_chunk, 2 * (self._rows_end - self._rows_start)))
        t = self._time_base + (start + np.arange(size)) * dt
        chunk = rk4_maps(
            self._coefficients_at, t, np.full(size, dt), self._tau, self._D,
            self._stiffness, self._resolution,
        )
        rows = chunk.reshape(size, -1).tolist()
        if size == _MAX_CHUNK and previous and _settled(chunk, previous[-1]):
            self._settled = rows[-1]
        self._rows, self._rows_start, self._rows_end = rows, start, start + size
        return rows[0]

    def step(
        self, dt: float, goal: ArrayLike, goal_velocity: ArrayLike | None = None
    ) -> Array:
        """Advance by ``dt`` seconds towards ``goal``; return the new position (d,).

        Parameters
        ----------
        dt : float
            Step length (s), > 0.
        goal : array_like, shape (d,)
            The goal during this step (the latest observation of the partner's hand). A
            float ndarray of shape (d,) takes the fast path; other forms are checked and
            converted first (about 1 µs more).
        goal_velocity : array_like, shape (d,), optional
            Goal velocity dg/dt in m/s (units of x per second) for the term of eq 11. None:
            backward difference of this goal and the previous step's goal over the previous
            step's length (zero at the first step), as :meth:`DMP.rollout` does.

        Raises
        ------
        ValueError
            If ``dt`` is not a positive finite number, or ``goal``/``goal_velocity`` are not
            finite with d entries.
        """
        if self._ratio != 1.0:
            return self._step_scaled(dt, goal, goal_velocity)
        # hot path of a 500 Hz - 1 kHz loop: plain floats, no numpy until the result. The
        # inputs are checked on the result: a non-finite goal or velocity makes it non-finite
        # (IEEE: 0 * inf and 0 * nan are nan), a wrong length or type fails the arithmetic;
        # then they are checked and converted one by one, and the step made again
        steps = self._steps
        if dt == self._fixed_dt and steps < self._rows_end:
            row = self._rows[steps - self._rows_start]
        else:
            row = self._row_for(dt)
            steps = self._steps  # 0 if dt changed
        try:
            g = goal.tolist()
            if goal_velocity is None:
                gd = self._backward_difference(g)
            else:
                gd = goal_velocity.tolist()
            xs, vs, total = self._kernel(row, self._xs, self._vs, g, gd, self._x0)
        except (AttributeError, TypeError, ValueError):  # not arrays, wrong length, not numbers
            total = math.nan
        if total - total != 0.0:  # inf or nan, or not computed
            g = _as_floats(goal, self._n_dims, "goal")
            gd = (
                self._backward_difference(g) if goal_velocity is None
                else _as_floats(goal_velocity, self._n_dims, "goal_velocity")
            )  # fmt: skip
            xs, vs, total = self._kernel(row, self._xs, self._vs, g, gd, self._x0)
            if total - total != 0.0:
                raise ValueError(
                    f"step overflowed (goal {g}, goal_velocity {gd}): inputs too large for "
                    "floats"
                )
        self._xs = xs
        self._vs = vs
        self._steps = steps + 1
        self._goal = g
        self._last_dt = dt
        return np.array(xs)

    def ahead(
        self, dt: float, counts: list[int], goal: ArrayLike, goal_velocity: ArrayLike
    ) -> Array:
        """Positions (len(counts), d) after ``counts[i]`` (non-decreasing) more steps of
        ``dt`` toward ``goal`` with ``goal_velocity`` held: what as many :meth:`step` calls
        would give, without moving this integrator (a copy steps; a preview of the motion).

        Raises
        ------
        ValueError
            As :meth:`step`.
        """
        twin = copy.copy(self)  # its state lists are replaced by each step, never mutated
        g = _as_floats(goal, self._n_dims, "goal")
        gd = _as_floats(goal_velocity, self._n_dims, "goal_velocity")
        positions, done = [], 0
        for count in counts:
            while done < count:
                if twin._ratio != 1.0:
                    twin._step_scaled(dt, g, gd)
                else:
                    twin._step_floats(dt, g, gd)
                done += 1
            positions.append(twin._xs)
        return np.array(positions, dtype=float).reshape(len(positions), self._n_dims)

    def _step_floats(self, dt: float, g: list[float], gd: list[float]) -> None:
        """:meth:`step` at the demonstration's tau on checked floats, with no result array."""
        steps = self._steps
        if dt == self._fixed_dt and steps < self._rows_end:
            row = self._rows[steps - self._rows_start]
        else:
            row = self._row_for(dt)
            steps = self._steps
        xs, vs, total = self._kernel(row, self._xs, self._vs, g, gd, self._x0)
        if total - total != 0.0:
            raise ValueError(
                f"step overflowed (goal {g}, goal_velocity {gd}): inputs too large for floats"
            )
        self._xs, self._vs, self._steps, self._goal, self._last_dt = xs, vs, steps + 1, g, dt

    def _step_scaled(
        self, dt: float, goal: ArrayLike, goal_velocity: ArrayLike | None
    ) -> Array:
        """:meth:`step` at a tau other than the demonstration's (see :meth:`set_tau`)."""
        if not 0.0 < dt < math.inf:
            raise ValueError(f"dt must be a positive finite number of seconds, got {dt!r}")
        ratio = self._ratio
        h = dt * ratio  # demonstration seconds
        g = _as_floats(goal, self._n_dims, "goal")
        gd = (
            self._backward_difference(g) if goal_velocity is None
            else _as_floats(goal_velocity, self._n_dims, "goal_velocity")
        )  # fmt: skip
        gd = [value / ratio for value in gd]  # tau dg/dt = tau0 dg/dt'
        steps = self._steps
        if h == self._fixed_dt and steps < self._rows_end:
            row = self._rows[steps - self._rows_start]
        else:
            # tau is held for a while (TimingCoupler): compute a few steps' maps at once
            row = self._row_for(h, _SCALED_CHUNK)
            steps = self._steps
        xs, vs, total = self._kernel(row, self._xs, self._vs, g, gd, self._x0)
        if total - total != 0.0:
            raise ValueError(
                f"step overflowed (goal {g}, goal_velocity {gd}): inputs too large for floats"
            )
        self._xs = xs
        self._vs = vs
        self._steps = steps + 1
        self._goal = g
        self._last_dt = dt
        self._lag += dt - h
        return np.array(xs)

    def _backward_difference(self, goal: list[float]) -> list[float]:
        """Goal velocity: backward difference over the previous step (the time between the
        previous goal and this one), zero at the first step: what rollout does."""
        last_dt = self._last_dt
        if last_dt > 0.0:
            return [(a - b) / last_dt for a, b in zip(goal, self._goal, strict=True)]
        return [0.0] * self._n_dims


def _settled(chunk: Array, before: list[float]) -> bool:
    """Whether the maps of ``chunk`` (n, d, 12) equal ``before`` (the map preceding it) to
    round-off: the coefficients have settled (phase ~0, weighting ~1), so further maps are
    the same and the last can be reused without changing the result beyond 1e-15."""
    chunk = chunk.reshape(len(chunk), -1)
    scale = 1.0 + np.abs(chunk[-1])
    return bool(np.all(np.abs(chunk - np.asarray(before)) <= 1e-15 * scale))


@functools.cache
def affine_step_kernel(n_dims: int) -> Callable[..., tuple[list[float], list[float], float]]:
    """The scalar step ``(row, xs, vs, g, gd, x0) -> (xs', vs', sum)`` for ``n_dims`` dimensions.

    ``row`` is one step map flattened (``n_dims * ROW_WIDTH`` floats, see :func:`rk4_maps`);
    the other arguments are sequences of ``n_dims`` floats; ``sum`` adds up the new state, so
    one test of it tells whether any entry overflowed or is nan. The update of each dimension is
    written out (generated once per ``n_dims``): a loop over dimensions with tuple unpacking
    costs a third more in the online step, whose budget is about 2 us. Raises ValueError or
    TypeError for arguments of the wrong length or type.
    """
    if not 1 <= n_dims <= 64:
        raise ValueError(f"n_dims must be in [1, 64], got {n_dims!r}")
    names = ("x", "v", "g", "gd", "s")
    unpack = [f"({', '.join(f'{n}_{j}' for j in range(n_dims))},) = {arg}"
              for n, arg in zip(names, ("xs", "vs", "g", "gd", "x0"), strict=True)]

    def affine(j: int, columns: tuple[int, ...]) -> str:
        # sum of row[column] * input over (x, v, g, gd, x0), plus the constant column
        inputs = [f"{n}_{j}" for n in names]
        products = [
            f"row[{ROW_WIDTH * j + k}] * {u}" for k, u in zip(columns[:-1], inputs, strict=True)
        ]
        return " + ".join(products) + f" + row[{ROW_WIDTH * j + columns[-1]}]"

    new_x = [affine(j, (0, 1, 4, 5, 6, 7)) for j in range(n_dims)]  # p00 p01 qg0 qd0 qx0 c0
    new_v = [affine(j, (2, 3, 8, 9, 10, 11)) for j in range(n_dims)]  # p10 p11 qg1 qd1 qx1 c1
    assign = [f"nx_{j} = {e}" for j, e in enumerate(new_x)]
    assign += [f"nv_{j} = {e}" for j, e in enumerate(new_v)]
    xs_new = ", ".join(f"nx_{j}" for j in range(n_dims))
    vs_new = ", ".join(f"nv_{j}" for j in range(n_dims))
    total = " + ".join([f"nx_{j}" for j in range(n_dims)] + [f"nv_{j}" for j in range(n_dims)])
    source = (
        "def kernel(row, xs, vs, g, gd, x0):\n"
        + "".join(f"    {line}\n" for line in unpack + assign)
        + f"    return [{xs_new}], [{vs_new}], {total}\n"
    )
    namespace: dict = {}
    exec(compile(source, f"<affine_step_kernel({n_dims})>", "exec"), namespace)
    return namespace["kernel"]


def _as_floats(values: ArrayLike, n_dims: int, name: str) -> list[float]:
    """``values`` as a list of ``n_dims`` finite floats, or ValueError naming ``name``."""
    try:
        items = np.asarray(values, dtype=float).reshape(-1).tolist()
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name} must be {n_dims} numbers, got {values!r} ({err})") from None
    if len(items) != n_dims:
        raise ValueError(f"{name} must have {n_dims} entries, got {len(items)}")
    for value in items:
        if not math.isfinite(value):
            raise ValueError(f"{name} must be finite, got {items}")
    return items

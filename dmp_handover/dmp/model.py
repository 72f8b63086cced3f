"""The DMP: learning from one demonstration, rollout, online stepping, YAML (docs/dmp.md)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dmp_handover.dmp.basis import GaussianBasis, forcing_shape, gaussian_basis
from dmp_handover.dmp.formulations import FORMULATIONS, Coefficients, rhs_split
from dmp_handover.dmp.integrator import DMPIntegrator, backward_difference, integrate, rk4_maps
from dmp_handover.dmp.io import dmp_fields_from_dict, dmp_to_dict, read_dmp_fields, save_dmp
from dmp_handover.dmp.learning import demonstration_derivatives, fit_forcing_weights
from dmp_handover.dmp.parameters import check_parameters
from dmp_handover.dmp.phase import phase
from dmp_handover.dmp.weighting import goal_weight

Array = NDArray[np.float64]

#: Time covered by a precomputed step table, in units of tau (see DMP.step_table).
TABLE_HORIZON_TAU = 4.0
#: Shortest demonstration accepted (s).
MIN_TAU_S = 1e-3
#: Most steps in one table (at 1 ms and tau = 2 s, 8000: 2.3 MB for 3 dimensions).
MAX_TABLE_STEPS = 50_000


@dataclass(frozen=True)
class DMP:
    """A learned Dynamic Movement Primitive of d dimensions sharing one canonical system.

    Create it with :meth:`DMP.learn` (or :meth:`DMP.load`); reproduce or adapt it with
    :meth:`rollout` (offline) or :meth:`start` and :meth:`DMPIntegrator.step` (online).

    Attributes
    ----------
    formulation : str
        ``"original"`` (eq 1-4), ``"bio"`` (eq 5) or ``"decoupled"`` (eq 7-11).
    K, D, alpha, kv : float
        Stiffness, damping, phase decay (eq 4), goal-velocity gain (eq 11).
    mu, sigma : ndarray, shape (d,)
        Weighting of eq 9 per dimension, normalised time.
    tau : float
        Duration of the demonstration (s).
    x0, goal : ndarray, shape (d,)
        Start and goal of the demonstration.
    weights : ndarray, shape (d, n_basis)
        Forcing-term weights (eq 2, 8).
    """

    formulation: str
    n_basis: int
    K: float
    D: float
    alpha: float
    mu: Array
    sigma: Array
    kv: float
    tau: float
    x0: Array
    goal: Array
    weights: Array
    demo_t: Array | None = None
    demo_y: Array | None = None
    one_dimensional: bool = False
    metadata: dict[str, Any] = field(default_factory=dict)
    # step tables by (period, horizon): the read-only array and its rows as Python floats
    _tables: dict[tuple[float, float], tuple[Array, list]] = field(
        default_factory=dict, init=False, repr=False, compare=False
    )

    # -- learning --------------------------------------------------------------------------
    @classmethod
    def learn(
        cls,
        t: ArrayLike,
        y: ArrayLike,
        formulation: str = "decoupled",
        n_basis: int = 50,
        K: float = 150.0,
        D: float | None = None,
        alpha: float = 4.0,
        mu: float | ArrayLike = 0.7,
        sigma: float | ArrayLike = 0.05,
        kv: float = 0.0,
        metadata: Mapping[str, Any] | None = None,
    ) -> DMP:
        r"""Learn a DMP from one demonstration (eq 6, eq 10).

        The demonstration's derivatives come from a Savitzky-Golay differentiator
        (:func:`~dmp_handover.dmp.learning.demonstration_derivatives`); the desired forcing
        term is isolated from the transformation system and fitted by least squares:

        .. math::

            f_{des} = \frac{1}{K}\left(\tau\dot v - K(g - x) + Dv + K(g - x_0)s\right)
            \quad \text{(eq 6, bio)}

        .. math::

            (1 - w_g) f_w = \tau\dot v - w_g K(g - x) + Dv - (1 - w_g)(x_0 - x)
            \quad \text{(eq 10 multiplied by } 1 - w_g \text{, decoupled)}

        with :math:`v = \tau\dot x` and :math:`\dot v = \tau \ddot x`.

        Parameters
        ----------
        t : array_like, shape (T,)
            Strictly increasing sample times (s), not necessarily uniform.
            :math:`\tau = t_{T-1} - t_0`.
        y : array_like, shape (T,) or (T, d)
            Demonstrated positions. :math:`x_0` = y[0], goal = y[-1].
        formulation : str
            ``"original"``, ``"bio"`` or ``"decoupled"``.
        n_basis : int
            Number of Gaussian basis functions (eq 3), at most T.
        K : float
            Stiffness, > 0.
        D : float, optional
            Damping, >= 0; None for critical damping :math:`2\sqrt{K}`.
        alpha : float
            Phase decay of the canonical system (eq 4), > 0.
        mu, sigma : float or array_like of length d
            Weighting function of eq 9 in normalised time (decoupled), sigma > 0.
        kv : float
            Goal-velocity gain of eq 11 (decoupled only), in the time-scaled units of
            docs/dmp.md: ``kv = D`` removes the lag behind a goal at constant speed.
        metadata : mapping, optional
            Free information stored with the DMP (source recording, frame, ...).

        Returns
        -------
        DMP

        Raises
        ------
        ValueError
            Mismatched shapes, non-increasing or non-finite ``t``, non-finite ``y``, fewer
            samples than basis functions, an unknown formulation, out-of-range parameters,
            ``kv`` with a formulation other than decoupled, or for ``original`` a dimension
            whose goal equals its start (eq 1 scales the forcing by g - x0).
        """
        t_arr, y_arr, one_dimensional = _check_demonstration(t, y)
        n_dims = y_arr.shape[1]
        params = check_parameters(formulation, n_basis, K, D, alpha, mu, sigma, kv, n_dims)
        if len(t_arr) < params["n_basis"]:
            raise ValueError(
                f"t: {len(t_arr)} samples are fewer than n_basis={params['n_basis']} basis "
                "functions"
            )
        tau = float(t_arr[-1] - t_arr[0])
        if tau < MIN_TAU_S:
            raise ValueError(f"t: the demonstration lasts {tau:.3g} s, expected at least "
                             f"{MIN_TAU_S:g} s")
        x0 = y_arr[0].copy()
        goal = y_arr[-1].copy()
        if params["formulation"] == "original":
            amplitude = np.max(np.abs(y_arr - x0), axis=0)
            flat = np.abs(goal - x0) <= 1e-9 * np.maximum(amplitude, 1e-300)
            flat |= np.abs(goal - x0) == 0.0
            if np.any(flat):
                raise ValueError(
                    f"y: the original formulation scales its forcing term by g - x0 (eq 1), and "
                    f"dimension(s) {np.flatnonzero(flat).tolist()} end where they start; use "
                    "'bio' or 'decoupled'"
                )
        dmp = cls(
            tau=tau, x0=x0, goal=goal, weights=np.zeros((n_dims, params["n_basis"])),
            demo_t=t_arr, demo_y=y_arr, one_dimensional=one_dimensional,
            metadata=dict(metadata or {}), **params,
        )
        weights = dmp._fit_weights()
        if not np.all(np.isfinite(weights)):
            raise ValueError(
                "y: learning gave non-finite forcing weights (values or time scales too extreme "
                "for double precision)"
            )
        return replace(dmp, weights=weights)

    def _fit_weights(self) -> Array:
        t_u, x, xd, xdd = demonstration_derivatives(self.demo_t, self.demo_y)
        time = t_u - t_u[0]
        s = phase(time, self.tau, self.alpha)[:, None]
        w_g = self._goal_weight(time)
        v = self.tau * xd
        rest, multiplier = rhs_split(
            self.formulation, s, w_g, self.K, self.D, x, v, self.goal, self.x0
        )
        target = self.tau**2 * xdd - rest
        return fit_forcing_weights(self.basis, s[:, 0], multiplier, target)

    def with_parameters(self, **changes: Any) -> DMP:
        """A DMP relearned from the same demonstration with some parameters changed.

        Accepts ``formulation, n_basis, K, D, alpha, mu, sigma, kv``; ``D=None`` means critical
        damping. Changing only ``kv`` needs no refit (the demonstration's goal is static).

        Raises
        ------
        ValueError
            An unknown parameter name, an invalid value, or a DMP without its demonstration.
        """
        allowed = {"formulation", "n_basis", "K", "D", "alpha", "mu", "sigma", "kv"}
        unknown = set(changes) - allowed
        if unknown:
            raise ValueError(f"with_parameters: unknown parameter(s) {sorted(unknown)}")
        current = {
            "formulation": self.formulation, "n_basis": self.n_basis, "K": self.K, "D": self.D,
            "alpha": self.alpha, "mu": self.mu, "sigma": self.sigma, "kv": self.kv,
        }
        if "K" in changes and "D" not in changes and math.isclose(self.D, 2 * math.sqrt(self.K)):
            current["D"] = None  # keep critical damping when K changes
        current.update(changes)
        if set(changes) <= {"kv"}:
            params = check_parameters(n_dims=self.n_dims, **current)
            return replace(self, kv=params["kv"])
        if self.demo_t is None or self.demo_y is None:
            raise ValueError("with_parameters: this DMP carries no demonstration to relearn from")
        return DMP.learn(self.demo_t, self.demo_y, metadata=self.metadata, **current)

    # -- the model -------------------------------------------------------------------------
    @property
    def n_dims(self) -> int:
        """Number of dimensions d."""
        return int(self.x0.shape[0])

    @cached_property
    def basis(self) -> GaussianBasis:
        """The Gaussian basis functions of the forcing term (eq 3), shared by the DMPs with
        the same ``n_basis`` and ``alpha``."""
        return gaussian_basis(self.n_basis, self.alpha)

    def _goal_weight(self, time: Array) -> Array:
        """Weight of the goal attractor w_g (eq 9 × Fig 4) at times (n,), shape (n, d)."""
        return goal_weight(np.asarray(time)[:, None] / self.tau, self.mu, self.sigma)

    def goal_attractor_weight(self, time: ArrayLike) -> Array:
        """Weight of the goal attractor at ``time`` (s), shape (n, d).

        ``original``: 1 (its goal attractor K(g - x) is never scaled); ``bio``: 1 - s (eq 5);
        ``decoupled``: w_g (eq 9 times the linear term of Fig 4).
        """
        time = np.atleast_1d(np.asarray(time, dtype=float))
        if self.formulation == "decoupled":
            return self._goal_weight(time)
        if self.formulation == "bio":
            s = phase(time, self.tau, self.alpha)[:, None]
            return np.broadcast_to(1.0 - s, (len(time), self.n_dims)).copy()
        return np.ones((len(time), self.n_dims))

    def coefficients(self, time: Array) -> Coefficients:
        """Coefficients of the transformation system at ``time`` (s), each (n, d)."""
        s = phase(time, self.tau, self.alpha)[:, None]
        F = forcing_shape(self.basis, self.weights, s[:, 0])
        w_g = self._goal_weight(time) if self.formulation == "decoupled" else None
        return FORMULATIONS[self.formulation](s, w_g, F, self.K, self.kv)

    # -- reproduction ----------------------------------------------------------------------
    def rollout(
        self,
        t_eval: ArrayLike,
        goal: ArrayLike | None = None,
        x0: ArrayLike | None = None,
        goal_velocity: ArrayLike | None = None,
    ) -> Array:
        """Integrate the DMP from rest at ``x0`` over ``t_eval``.

        Parameters
        ----------
        t_eval : array_like, shape (n,)
            Strictly increasing times (s) starting at 0 (time since the motion started).
        goal : array_like, optional
            None: the demonstration's goal; shape (d,): a constant goal; shape (n, d): the
            goal sampled on ``t_eval`` (e.g. the observed hand), held over each step.
        x0 : array_like, shape (d,), optional
            Start; None: the demonstration's start.
        goal_velocity : array_like, shape (n, d), optional
            dg/dt (m/s) on ``t_eval`` for the term of eq 11; None: backward differences of
            the goal samples (causal, zero at the first sample), exactly what
            :meth:`DMPIntegrator.step` does without a velocity.

        Returns
        -------
        positions : ndarray, shape (n, d), or (n,) for a DMP learned from 1-D samples.

        Raises
        ------
        ValueError
            Invalid shapes, non-finite values, or ``t_eval`` not starting at 0 / not
            strictly increasing.
        """
        t = _check_times(t_eval, "t_eval")
        if abs(t[0]) > 1e-9 * max(1.0, abs(t[-1])):
            raise ValueError(f"t_eval must start at 0 (time since motion start), got {t[0]}")
        n = len(t)
        start = self._check_point(x0, "x0", self.x0)
        goals = self._check_goal_samples(goal, n, "goal")
        if goal_velocity is None:
            velocities = backward_difference(t, goals) if n > 1 else np.zeros_like(goals)
        else:
            velocities = self._check_goal_samples(goal_velocity, n, "goal_velocity",
                                                  allow_none=False)
        if n == 1:
            out = start[None, :].copy()
        else:
            h = np.diff(t)
            rows = rk4_maps(
                self.coefficients, t[:-1], h, self.tau, self.D, self.K, self.time_resolution
            )
            out = integrate(rows, start, goals, velocities)
            if not np.all(np.isfinite(out)):
                raise ValueError("rollout overflowed: goal, x0 or goal_velocity too large for "
                                 "double precision")
        return out[:, 0] if self.one_dimensional else out

    def start(self, x0: ArrayLike | None = None, goal: ArrayLike | None = None) -> DMPIntegrator:
        """An online integrator at rest at ``x0`` (default: the demonstration's start).

        ``goal`` (default: the demonstration's goal) is the goal until the first step gives
        one (:attr:`DMPIntegrator.goal`).
        """
        start = self._check_point(x0, "x0", self.x0)
        initial_goal = self._check_point(goal, "goal", self.goal)
        return DMPIntegrator(
            self.coefficients,
            lambda time: self.goal_attractor_weight(time)[0],
            lambda time: float(phase(time, self.tau, self.alpha)),
            self.tau, self.D, start, initial_goal, table_for=self._cached_table,
            stiffness=self.K, resolution=self.time_resolution,
        )

    @property
    def time_resolution(self) -> float:
        """Longest integration substep (s) that resolves the coefficients in time.

        Half the time between basis centres, a quarter of the phase's time constant
        tau / alpha, and for the decoupled DMP half the weighting's sigma (in seconds), but not
        below tau / 2000: a step coarser than this is split
        (:func:`rk4_maps`), so the result does not depend on how coarsely the caller samples.
        """
        spacing = self.tau / max(self.n_basis - 1, 1)
        # the basis functions' spacing, and the phase's own time constant tau / alpha
        resolution = min(0.5 * spacing, 0.25 * self.tau / self.alpha)
        if self.formulation == "decoupled":
            resolution = min(resolution, 0.5 * float(np.min(self.sigma)) * self.tau)
        # a near-step weighting (sigma -> 0) is not resolved by any step: do not chase it
        return max(resolution, self.tau / 2000.0)

    def _cached_table(self, dt: float) -> list | None:
        """The rows of the step table at ``dt`` as nested lists of floats if
        :meth:`step_table` computed it, else None (what :class:`DMPIntegrator` steps through)."""
        for (period, _), (_table, rows) in self._tables.items():
            if period == dt:
                return rows
        return None

    def step_table(self, dt: float, horizon: float | None = None) -> Array:
        """Step maps at a fixed period ``dt`` from t = 0, computed once and cached.

        Call it when configuring a control loop: integrators started afterwards use the table
        at that period, so a cycle costs a few multiply-adds and never the vectorised
        computation (without a table, maps are computed in chunks of 64 steps as needed).

        Parameters
        ----------
        dt : float
            Control period (s), > 0.
        horizon : float, optional
            Time covered (s); default ``TABLE_HORIZON_TAU`` times tau, past which the
            coefficients have long settled (the integrator computes further maps on the fly).

        Returns
        -------
        rows : ndarray, shape (n, d, 12), read-only.
        """
        if not (dt > 0.0 and math.isfinite(dt)):
            raise ValueError(f"dt must be a positive finite number of seconds, got {dt!r}")
        span = TABLE_HORIZON_TAU * self.tau if horizon is None else float(horizon)
        if not (span > 0.0 and math.isfinite(span)):
            raise ValueError(f"horizon must be positive and finite, got {horizon!r}")
        key = (float(dt), span)
        cached = self._tables.get(key)
        if cached is None:
            count = max(1, math.ceil(span / dt))
            if count > MAX_TABLE_STEPS:
                raise ValueError(
                    f"dt={dt!r} over {span:.3g} s makes {count} steps; a step table holds at "
                    f"most {MAX_TABLE_STEPS} (the integrator needs none: it computes maps as "
                    "it goes)"
                )
            t = np.arange(count) * dt
            table = rk4_maps(
                self.coefficients, t, np.full(count, dt), self.tau, self.D, self.K,
                self.time_resolution,
            )
            table.flags.writeable = False
            if len(self._tables) >= 4:  # a few periods at most (a node and a test)
                self._tables.clear()
            # converted once here, where a loop is configured, not in its cycles
            cached = self._tables[key] = (table, table.reshape(len(table), -1).tolist())
        return cached[0]

    def step_maps(self, dt: float, count: int) -> Array:
        """The maps of the first ``count`` steps at a fixed period ``dt`` from t = 0.

        The step table's (:meth:`step_table`, computed once and cached) as far as it reaches,
        and past it maps computed the same way, as :class:`DMPIntegrator` does when it steps
        past the table: so :func:`~dmp_handover.dmp.integrator.integrate` over these maps and
        the online integrator stepping at ``dt`` agree to round-off.

        Returns
        -------
        rows : ndarray, shape (count, d, 12)
        """
        count = int(count)
        if count < 0:
            raise ValueError(f"count must be >= 0, got {count}")
        table = self.step_table(dt)
        if count <= len(table):
            return table[:count]
        t = (len(table) + np.arange(count - len(table))) * float(dt)
        extra = rk4_maps(
            self.coefficients, t, np.full(len(t), float(dt)), self.tau, self.D, self.K,
            self.time_resolution,
        )
        return np.concatenate([table, extra])

    # -- input checks ----------------------------------------------------------------------
    def _check_point(self, value: ArrayLike | None, name: str, default: Array) -> Array:
        if value is None:
            return default.copy()
        arr = np.asarray(value, dtype=float)
        if arr.ndim == 0 and self.n_dims == 1:
            arr = arr.reshape(1)
        if arr.shape != (self.n_dims,):
            raise ValueError(f"{name} must have shape ({self.n_dims},), got {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} must be finite, got {arr}")
        return arr

    def _check_goal_samples(
        self, value: ArrayLike | None, n: int, name: str, allow_none: bool = True
    ) -> Array:
        if value is None and allow_none:
            return np.broadcast_to(self.goal, (n, self.n_dims)).copy()
        arr = np.asarray(value, dtype=float)
        d = self.n_dims
        if arr.ndim == 0 and d == 1:
            arr = arr.reshape(1)
        if arr.ndim == 1 and d == 1 and arr.shape[0] == n:
            arr = arr[:, None]
        if arr.shape == (d,):
            arr = np.broadcast_to(arr, (n, d)).copy()
        if arr.shape != (n, d):
            raise ValueError(f"{name} must have shape ({d},) or ({n}, {d}), got {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} must be finite")
        return arr

    # -- persistence -----------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """A plain, YAML-ready dictionary of the DMP (see :mod:`dmp_handover.dmp.io`)."""
        return dmp_to_dict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], source: str = "DMP data") -> DMP:
        """Rebuild a DMP from :meth:`to_dict`'s output; ValueError naming ``source``."""
        return cls(**dmp_fields_from_dict(data, source))

    def save(self, path: str | Path) -> Path:
        """Write the DMP as human-readable YAML (parameters, weights, demonstration)."""
        return save_dmp(self, Path(path))

    @classmethod
    def load(cls, path: str | Path) -> DMP:
        """Read a DMP written by :meth:`save`; ValueError naming the file if it is unusable."""
        return cls(**read_dmp_fields(Path(path)))


# -- argument checks (once, at the boundary) ---------------------------------------------------
# Samples closer than this fraction of the median interval are duplicates (a re-sent stamp):
# differentiating through them would turn sub-millimetre noise into km/s.
_MIN_INTERVAL_RATIO = 1e-6


def _check_times(t: ArrayLike, name: str) -> Array:
    arr = np.asarray(t, dtype=float)
    if arr.ndim != 1 or arr.shape[0] < 1:
        raise ValueError(f"{name} must be a non-empty 1-D array, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite")
    if arr.shape[0] > 1 and not np.all(np.diff(arr) > 0):
        raise ValueError(f"{name} must be strictly increasing")
    return arr


def _check_demonstration(t: ArrayLike, y: ArrayLike) -> tuple[Array, Array, bool]:
    t_arr = _check_times(t, "t")
    if len(t_arr) < 2:
        raise ValueError("t must hold at least 2 samples")
    intervals = np.diff(t_arr)
    # none is tight if the shortest is above the ratio of the longest (the median's bound):
    # then the median is not needed
    if intervals.min() < _MIN_INTERVAL_RATIO * intervals.max() and np.any(
        tight := intervals < _MIN_INTERVAL_RATIO * np.median(intervals)
    ):
        k = int(np.flatnonzero(tight)[0])
        raise ValueError(
            f"t: samples {k} and {k + 1} are {intervals[k]:.3g} s apart, less than "
            f"{_MIN_INTERVAL_RATIO:g} of the median interval; drop or merge duplicate stamps"
        )
    y_arr = np.asarray(y, dtype=float)
    one_dimensional = y_arr.ndim == 1
    if one_dimensional:
        y_arr = y_arr[:, None]
    if y_arr.ndim != 2 or y_arr.shape[0] != t_arr.shape[0] or y_arr.shape[1] < 1:
        raise ValueError(f"y must have shape ({len(t_arr)},) or ({len(t_arr)}, d), got "
                         f"{np.shape(y)}")
    if not np.all(np.isfinite(y_arr)):
        raise ValueError("y must be finite")
    return t_arr, y_arr.copy(), one_dimensional



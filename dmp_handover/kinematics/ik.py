"""Task-priority damped least-squares inverse kinematics for a 7-joint arm, on a Pinocchio model.

Three tasks in strict priority, solved by a damped pseudo-inverse at each level and projected into
the null space of the levels above (Siciliano and Slotine 1991; Chiaverini 1997):

1. the tool position (3 rows, always),
2. the tool orientation (optional): the full orientation (3 rows), or only the direction of the
   tool z axis, the palm normal (2 rows, the roll about it left free),
3. a joint posture (what is left of the null space: the elbow swivel, kept human-like).

Joint limits are never exceeded: a joint that a step would push beyond a limit is clamped there and
the step is solved again without it (a one-pass active set). In a control loop the step is
bounded joint by joint (``max_joint_step``, the velocity limits times the cycle): the lower tasks
give way first, and only if the position step alone is too large is it scaled down as a whole,
keeping its Cartesian direction.

The forward kinematics and the Jacobians come from Pinocchio (``computeFrameJacobian``,
``updateFramePlacement``); nothing here differentiates the chain by hand. The hot path is one
iteration: Pinocchio, a few small products and three small Cholesky solves (LAPACK ``dposv``),
with no projector matrix formed.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import pinocchio as pin
from scipy.linalg import lapack

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_DPOSV = lapack.dposv
_CONVERGED_M = 1e-5  # off-line IK: residuals above these are a stall, worth a restart
_CONVERGED_RAD = 1e-2


class IkResult(NamedTuple):
    """What an inverse kinematics call gives back.

    Attributes
    ----------
    q : numpy.ndarray
        Joint positions (7,), rad, always within the joint limits and finite.
    position_error_m : float
        Distance from the tool at ``q`` to the requested position (forward kinematics of ``q``,
        not an estimate); ``inf`` when the request was not finite.
    reached : bool
        ``position_error_m`` is within the solver's tolerance (1 mm by default). ``False`` for an
        unreachable target (``q`` then brings the tool as near as the arm allows) and while a
        step-bounded control loop is still catching up with a jump of the target.
    """

    q: np.ndarray
    position_error_m: float
    reached: bool


class TaskPriorityIk:
    """Damped least-squares IK on one frame of a Pinocchio model (not thread-safe: own buffers).

    The step of one iteration, with :math:`J_p, J_o` the linear and angular rows of the frame
    Jacobian (world-aligned), :math:`e_p` the position error and :math:`e_o = \\log(R_d R^T)` the
    orientation error (for the palm normal alone: the two rows of :math:`R^T J_o` and of the axis
    :math:`z \\times z_d` across the tool z axis), both clamped in length (at most
    ``max_position_step_m`` and ``max_rotation_step`` per iteration):

    .. math::

        J_p^{\\#} = J_p^T (J_p J_p^T + \\lambda_p^2 I)^{-1}, \\quad
        \\lambda_p^2 = \\lambda_0^2 + \\lVert e_p \\rVert^2, \\quad
        N_1 = I - J_p^T (J_p J_p^T + \\lambda_N^2 I)^{-1} J_p

        \\tilde J_o = J_o N_1, \\quad
        \\tilde J_o^{\\#} = \\tilde J_o^T (\\tilde J_o \\tilde J_o^T + \\lambda_o^2 I)^{-1}, \\quad
        N_2 = N_1 - \\tilde J_o^{\\#} \\tilde J_o

        \\Delta q = J_p^{\\#} e_p + \\tilde J_o^{\\#} (\\gamma e_o - J_o J_p^{\\#} e_p)
                  + N_2 \\, k_q W (q_r - q)

    All of it is solved in joint coordinates scaled by the speed limits, :math:`J \\to J S`,
    :math:`\\Delta q = S \\Delta q_s`, with
    :math:`S = \\mathrm{diag}(\\dot q_{max}) / \\max \\dot q_{max}`: the least-norm step
    minimises :math:`\\sum_i (\\Delta q_i / \\dot q_{max,i})^2`, so the fast wrist takes its
    share and the slow shoulder (A1, A2: 110 deg/s) is not the first to saturate.

    The position damping grows with the error (Levenberg-Marquardt, as in Sugihara 2011,
    "Solvability-unconcerned inverse kinematics by the Levenberg-Marquardt method"): full
    Gauss-Newton steps near the solution, short smooth steps far from it, for an unreachable
    target (the iteration settles at the least-squares solution, the nearest point the arm can
    reach) and at the stretched-arm singularity.

    The projector has its own, tiny damping :math:`\\lambda_N \\ll \\lambda_p`: a damped
    :math:`N_1` is not a projector and lets the lower tasks pull the hand off its position by an
    amount proportional to :math:`\\lambda^2` (a few cm near the elbow limit with 1 cm of
    damping).

    No projector protects the hand at a kinematic singularity of the position task (the arm
    stretched toward a far target): there the lower tasks can bend the arm at no first-order
    cost and the iteration can stall a few mm short. So the orientation error is weighted by
    :math:`\\gamma = \\varepsilon^2 / (\\varepsilon^2 + \\lVert r \\rVert^2)`, where
    :math:`r = e_p - J_p J_p^{\\#} e_p = \\lambda_p^2 (J_p J_p^T + \\lambda_p^2 I)^{-1} e_p` is
    what the position step cannot achieve: about zero away from singularities (full orientation
    task, however fast the target moves), about :math:`e_p` at a stall, where the orientation then
    yields to the position.

    Parameters
    ----------
    model : pinocchio.Model
        A model with 7 revolute joints (nq = nv = 7).
    frame_id : int
        The controlled frame (the tool).
    lower, upper : numpy.ndarray
        Joint limits (7,), rad.
    rest_posture : numpy.ndarray
        Posture :math:`q_r` (7,) of the null-space task, rad.
    posture_weights : numpy.ndarray
        Diagonal :math:`W` (7,) of the posture task, >= 0.
    posture_gain : float
        :math:`k_q`, the fraction of the posture error corrected per iteration.
    position_damping_m : float
        :math:`\\lambda_0`, m: least damping of the position step.
    projector_damping_m : float
        :math:`\\lambda_N`, m: the (much smaller) damping of the projector :math:`N_1`.
    orientation_damping : float
        :math:`\\lambda_o`, rad.
    tolerance_m : float
        Position error under which the target counts as reached, m.
    max_position_step_m, max_rotation_step : float
        Clamp of the position (m) and orientation (rad) errors per iteration.
    orientation_yield_m : float
        :math:`\\varepsilon`: the orientation error is scaled by
        :math:`\\varepsilon^2 / (\\varepsilon^2 + \\lVert r \\rVert^2)`, m.
    velocity_limit : numpy.ndarray, optional
        Joint speed limits (7,), rad/s. With them, a control-loop call (:meth:`solve` with a
        step bound) infers its cycle :math:`dt = \\max_i(\\text{bound}_i / \\dot q_{max,i})`
        and runs the lower tasks at rates instead of per-iteration gains: the posture at
        ``posture_rate`` (1/s, :math:`k_q = \\min(k_q, \\text{rate}\\, dt)`), the orientation
        correction at most ``max_angular_rate`` (rad/s); so the null-space motion is a slow,
        smooth drift, the same at 100 Hz or 1 kHz, and does not saturate the joints.
    posture_rate, max_angular_rate : float
        See ``velocity_limit``.
    """

    def __init__(
        self,
        model: pin.Model,
        frame_id: int,
        lower: np.ndarray,
        upper: np.ndarray,
        rest_posture: np.ndarray,
        posture_weights: np.ndarray,
        posture_gain: float = 0.2,
        position_damping_m: float = 0.01,
        projector_damping_m: float = 1e-4,
        orientation_damping: float = 0.2,
        tolerance_m: float = 1e-3,
        max_position_step_m: float = 0.05,
        max_rotation_step: float = 0.3,
        orientation_yield_m: float = 5e-4,
        velocity_limit: np.ndarray | None = None,
        posture_rate: float = 5.0,
        max_angular_rate: float = 3.0,
    ) -> None:
        if model.nq != 7 or model.nv != 7:
            raise ValueError(f"model: expected 7 joints, got nq={model.nq}")
        self._model = model
        self._data = model.createData()
        self._frame_id = int(frame_id)
        self._lower = np.array(lower, dtype=float)
        self._upper = np.array(upper, dtype=float)
        self._rest = np.array(rest_posture, dtype=float)
        self._posture_weights = np.array(posture_weights, dtype=float)
        self._posture_gain = float(posture_gain)
        self._velocity_limit = None if velocity_limit is None else np.array(velocity_limit, float)
        self._posture_rate = float(posture_rate)
        self._max_angular_rate = float(max_angular_rate)
        self._lambda_p_sq = float(position_damping_m) ** 2
        self._lambda_null_sq = float(projector_damping_m) ** 2
        self._lambda_o_sq = float(orientation_damping) ** 2
        self.tolerance_m = float(tolerance_m)
        self._max_position_step = float(max_position_step_m)
        self._max_rotation_step = float(max_rotation_step)
        self._scale = (
            np.ones(7)
            if self._velocity_limit is None
            else self._velocity_limit / self._velocity_limit.max()
        )
        self._cycle_s: float | None = None
        self._use_cycle(None)
        self._yield_sq = float(orientation_yield_m) ** 2
        self._restart_seeds = []
        for a1 in (0.5 * math.pi, -0.5 * math.pi, 0.95 * math.pi, -0.95 * math.pi):
            seed = self._rest.copy()
            seed[0] = a1
            self._restart_seeds.append(np.clip(seed, self._lower, self._upper))
        self._lower_inner = self._lower + 1e-9
        self._upper_inner = self._upper - 1e-9
        self._eye3 = np.eye(3)
        self._lam_null_eye = np.eye(3) * self._lambda_null_sq
        self._lam_o_eye = np.eye(3) * self._lambda_o_sq
        self._lam_o_eye2 = np.eye(2) * self._lambda_o_sq
        self._lam_null_eye2 = np.eye(2) * self._lambda_null_sq
        self._perp = np.array([-1.0, 1.0])

    def _use_cycle(self, cycle_s: float | None) -> None:
        """Gains of the lower tasks: per iteration (None, off-line) or as rates over a cycle."""
        if cycle_s == self._cycle_s and cycle_s is not None:
            return
        self._cycle_s = cycle_s
        if cycle_s is None or not math.isfinite(cycle_s):
            self._weights = self._posture_weights * self._posture_gain
            self._rotation_clamp = self._max_rotation_step
        else:
            gain = min(self._posture_gain, self._posture_rate * cycle_s)
            self._weights = self._posture_weights * gain
            self._rotation_clamp = min(self._max_rotation_step, self._max_angular_rate * cycle_s)
        self._posture_scaled = self._weights / self._scale  # the posture step, as dq / s

    # -- one iteration ------------------------------------------------------------------------

    def _direction(
        self,
        q: np.ndarray,
        position: np.ndarray,
        rotation: np.ndarray | None,
        free: np.ndarray | None,
        committed: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray, float]:
        """The step Δq at q (the equation of the class docstring); ``free`` masks locked joints.

        ``committed``: a step already given to the locked joints (saturated ones), whose motion
        of the tool is taken off the position task.

        Returns the step of the position task, the step of the lower tasks (orientation and
        posture, in its null space) and the position error at ``q`` (before the step), m. The
        projectors are never formed: with :math:`Z = (J_p J_p^T + \\lambda_N^2 I)^{-1} J_p`,
        :math:`N_1 v = v - J_p^T (Z v)`, :math:`\\tilde J_o = J_o - (J_o J_p^T) Z`, and
        :math:`N_2 v = N_1 v - \\tilde J_o^{\\#} \\tilde J_o v`.
        """
        J = pin.computeFrameJacobian(self._model, self._data, q, self._frame_id, _LWA)
        placement = pin.updateFramePlacement(self._model, self._data, self._frame_id)
        e_p = position - placement.translation
        error = math.sqrt(e_p @ e_p)
        if error > self._max_position_step:
            e_p *= self._max_position_step / error
        if committed is not None:
            e_p -= J[:3] @ committed
        # Joint-space metric: the tasks are solved for dq / s (s the speed limits, normalised),
        # so the least-norm step shares the motion by the joints' speeds.
        posture = self._posture_scaled * (self._rest - q)
        if free is not None:
            J *= self._scale * free
            posture *= free
        else:
            J *= self._scale
        J_p = J[:3]
        JJt = J @ J_p.T  # (6, 3): [J_p J_p^T; J_o J_p^T]
        JJt_p = JJt[:3]
        # Levenberg-Marquardt damping: grows with the error, so that far (or unreachable)
        # targets and the stretched-arm singularity get short, smooth steps.
        x = _DPOSV(JJt_p + (self._lambda_p_sq + error * error) * self._eye3, e_p)[1]
        dq = x @ J_p  # J_p^T (J_p J_p^T + λ_p² I)^-1 e_p
        Z = _DPOSV(JJt_p + self._lam_null_eye, J_p)[1]
        posture -= (Z @ posture) @ J_p  # N_1 posture
        if rotation is None:
            return dq * self._scale, posture * self._scale, error
        if rotation.ndim == 2:  # full orientation
            J_o = J[3:]
            Jt = J_o - JJt[3:] @ Z  # J_o N_1
            e_o = pin.log3(rotation @ placement.rotation.T)
            angle = math.sqrt(e_o @ e_o)
        else:  # the tool z axis only (the palm normal); the roll about it is left free
            # Two rows, in the tool's own x and y axes: the rotations that tilt its z axis.
            R = placement.rotation
            across = R[:, :2].T
            J_o = across @ J[3:]
            Jt = J_o - (J_o @ J_p.T) @ Z
            # z × z_d in tool axes is (-d_y, d_x, 0), d = R^T z_d; its length is sin(angle).
            d = across @ rotation
            sine = math.sqrt(d @ d)
            angle = math.atan2(sine, R[:, 2] @ rotation)
            e_o = self._perp * d[::-1] * (angle / sine if sine > 1e-12 else 1.0)
        # Orientation yields where the position step falls short (see the class docstring):
        # the shortfall e_p - J_p J_p# e_p is exactly λ² x (λ² the damping of the position step).
        damping_sq = self._lambda_p_sq + error * error
        shortfall_sq = damping_sq * damping_sq * (x @ x)
        gain = self._yield_sq / (self._yield_sq + shortfall_sq)
        if angle * gain > self._rotation_clamp:
            gain = self._rotation_clamp / angle
        # The orientation step is damped (lambda_o); the projector of the posture below it is
        # not (lambda_N), for the same reason as at the position level.
        JtJt = Jt @ Jt.T
        full = rotation.ndim == 2
        step = _DPOSV(JtJt + (self._lam_o_eye if full else self._lam_o_eye2), gain * e_o - J_o @ dq)
        null = _DPOSV(JtJt + (self._lam_null_eye if full else self._lam_null_eye2), Jt @ posture)
        posture += (step[1] - null[1]) @ Jt
        return dq * self._scale, posture * self._scale, error

    def iterate(
        self,
        q: np.ndarray,
        position: np.ndarray,
        rotation: np.ndarray | None,
        bound: np.ndarray | None,
    ) -> tuple[np.ndarray, float]:
        """One bounded, limit-respecting step from ``q`` (within limits) toward the target.

        Returns the new joint positions and the position error at ``q`` (before the step).
        """
        primary, lower, error = self._direction(q, position, rotation, None)
        dq = self._within_bound(q, position, rotation, bound, None, primary, lower)
        q_free = q + dq
        q_new = np.minimum(np.maximum(q_free, self._lower), self._upper)
        if (q_new != q_free).any():
            # A joint hit its limit. Those already at a limit and pushed outward are locked and
            # the step is solved again without them: the other joints take over their part.
            locked = (q_new != q_free) & ((q <= self._lower_inner) | (q >= self._upper_inner))
            if locked.any():
                free = (~locked).astype(float)
                primary, lower, _ = self._direction(q, position, rotation, free)
                dq = self._within_bound(q, position, rotation, bound, free, primary, lower)
                q_new = np.minimum(np.maximum(q + dq, self._lower), self._upper)
        return q_new, error

    def _within_bound(
        self,
        q: np.ndarray,
        position: np.ndarray,
        rotation: np.ndarray | None,
        bound: np.ndarray | None,
        free: np.ndarray | None,
        primary: np.ndarray,
        lower: np.ndarray,
    ) -> np.ndarray:
        """The step ``primary + lower`` made to respect ``|Δq| <= bound`` joint by joint.

        Saturation in the null space (after Flacco, De Luca and Khatib 2012, simplified):

        - if the position step alone fits, the lower tasks are scaled by the largest
          :math:`\\alpha \\in [0, 1]` that keeps every joint within its bound;
        - otherwise the joint most beyond its bound is saturated (moved by exactly its bound),
          taken out of the task and the position step solved again with the others, which
          take over its share; repeated while some joint is beyond. Only if the saturated
          joints cannot make it (the hand asks for more than the arm can) is the step scaled
          down as a whole, keeping its Cartesian direction.
        """
        dq = primary + lower
        if bound is None or (np.abs(dq) <= bound).all():
            return dq
        if (np.abs(primary) <= bound).all():
            magnitude = np.abs(lower)
            moving = magnitude > 0.0
            headroom = bound[moving] - np.sign(lower[moving]) * primary[moving]
            alpha = min(1.0, float((headroom / magnitude[moving]).min())) if moving.any() else 1.0
            return primary + max(alpha, 0.0) * lower
        free = np.ones(7) if free is None else free.copy()
        committed = np.zeros(7)
        step = primary
        for _ in range(6):
            beyond = np.abs(step) / bound * free
            worst = int(np.argmax(beyond))
            if beyond[worst] <= 1.0:
                break
            committed[worst] = math.copysign(bound[worst], step[worst])
            free[worst] = 0.0
            step, _, _ = self._direction(q, position, rotation, free, committed)
            step = committed + step * free
        ratio = (np.abs(step) / bound).max()
        return step / ratio if ratio > 1.0 else step

    # -- public -------------------------------------------------------------------------------

    def position_error(self, q: np.ndarray, position: np.ndarray) -> float:
        """Distance (m) from the frame at ``q`` to ``position``, by forward kinematics."""
        pin.forwardKinematics(self._model, self._data, q)
        placement = pin.updateFramePlacement(self._model, self._data, self._frame_id)
        e = position - placement.translation
        return math.sqrt(e @ e)

    def _held(self, q_seed: np.ndarray) -> IkResult:
        """The answer to a non-finite request: the seed, made finite and clamped, not reached."""
        q = np.where(np.isfinite(q_seed), q_seed, self._rest)
        return IkResult(np.clip(q, self._lower, self._upper), math.inf, False)

    def solve(
        self,
        position: np.ndarray,
        q_seed: np.ndarray,
        rotation: np.ndarray | None = None,
        max_joint_step: np.ndarray | None = None,
        iterations: int = 1,
    ) -> IkResult:
        """``iterations`` steps from ``q_seed``; the total motion is bounded by ``max_joint_step``.

        Inputs are assumed well-shaped float arrays (the caller checks them). A non-finite value
        anywhere propagates to the final error (NaN arithmetic raises nothing here), which is
        checked once: such a request returns the seed (made finite, clamped), ``reached=False``.
        """
        if not math.isfinite(q_seed @ q_seed):
            return self._held(q_seed)
        if max_joint_step is not None and self._velocity_limit is not None:
            # the lower tasks are rates over the cycle: each iteration does its share
            cycle = float((max_joint_step / self._velocity_limit).max())
            self._use_cycle(cycle / max(1, iterations))
        else:
            self._use_cycle(None)
        q = np.minimum(np.maximum(q_seed, self._lower), self._upper)
        if max_joint_step is None:
            for _ in range(iterations):
                q = self.iterate(q, position, rotation, None)[0]
        elif iterations == 1:
            q = self.iterate(q, position, rotation, max_joint_step)[0]
        else:
            # Each iteration may use what is left of the per-call bound around the seed.
            start = q.copy()
            for _ in range(iterations):
                left = np.maximum(max_joint_step - np.abs(q - start), 1e-12)
                q = self.iterate(q, position, rotation, left)[0]
        error = self.position_error(q, position)
        if not math.isfinite(error):  # FK of a non-finite q is not finite either
            return self._held(q_seed)
        return IkResult(q, error, error <= self.tolerance_m)

    def converge(
        self,
        position: np.ndarray,
        q_seed: np.ndarray,
        rotation: np.ndarray | None = None,
        max_iterations: int = 300,
        step_tolerance: float = 1e-7,
    ) -> IkResult:
        """Iterate from ``q_seed`` until the step is below ``step_tolerance`` (rad) or the cap.

        A stall (position residual above 10 µm, or orientation residual above 0.6 deg) is a
        local minimum against the joint limits (typically a target behind the arm approached the
        short way until A2 and A5 hit their stops): the iteration starts again from the rest
        posture turned about A1, and the clearly better result is kept (the position first).
        """
        self._use_cycle(None)
        best = self._converge_from(
            np.clip(q_seed, self._lower, self._upper),
            position,
            rotation,
            max_iterations,
            step_tolerance,
        )
        best_score = self._score(best, position, rotation)
        for seed in self._restart_seeds:
            if best.position_error_m <= _CONVERGED_M and best_score[1] <= _CONVERGED_RAD:
                break
            result = self._converge_from(seed, position, rotation, max_iterations, step_tolerance)
            score = self._score(result, position, rotation)
            if score[0] < 0.5 * best_score[0] or (
                score[0] <= max(best_score[0], _CONVERGED_M) and score[1] < 0.5 * best_score[1]
            ):
                best, best_score = result, score  # clearly better, not the same nearest point
        return best

    def _score(
        self, result: IkResult, position: np.ndarray, rotation: np.ndarray | None
    ) -> tuple[float, float]:
        """(position residual m, orientation residual rad) of a result."""
        if rotation is None:
            return result.position_error_m, 0.0
        pin.forwardKinematics(self._model, self._data, result.q)
        current = pin.updateFramePlacement(self._model, self._data, self._frame_id).rotation
        if rotation.ndim == 2:
            return result.position_error_m, float(np.linalg.norm(pin.log3(rotation @ current.T)))
        return result.position_error_m, math.acos(max(-1.0, min(1.0, current[:, 2] @ rotation)))

    def _converge_from(
        self,
        q: np.ndarray,
        position: np.ndarray,
        rotation: np.ndarray | None,
        max_iterations: int,
        step_tolerance: float,
    ) -> IkResult:
        if rotation is not None:
            # Position first, then the orientation from there: taking both at once from a far
            # seed may swing the arm the long way round (A1 turned by 140 deg, forearm rolled),
            # a valid but far from human-like solution.
            q = self._iterate_to_rest(q, position, None, max_iterations, step_tolerance)
        q = self._iterate_to_rest(q, position, rotation, max_iterations, step_tolerance)
        error = self.position_error(q, position)
        if rotation is not None and error > self.tolerance_m:
            # The orientation held the hand off: finish on the position alone (it has priority).
            q = self._iterate_to_rest(q, position, None, max_iterations, step_tolerance)
            error = self.position_error(q, position)
        return IkResult(q, error, error <= self.tolerance_m)

    def _iterate_to_rest(
        self,
        q: np.ndarray,
        position: np.ndarray,
        rotation: np.ndarray | None,
        max_iterations: int,
        step_tolerance: float,
    ) -> np.ndarray:
        for _ in range(max_iterations):
            q_new, _ = self.iterate(q, position, rotation, None)
            moved = float(np.max(np.abs(q_new - q)))
            q = q_new
            if moved < step_tolerance:
                break
        return q

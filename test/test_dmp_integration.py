"""Accuracy of the integration scheme at control-loop steps (1 ms to 10 ms)."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from dmp_handover.dmp import DMP


def reference_solution(dmp, goal, t_eval):
    """The transformation system integrated by adaptive DOP853 at rtol 1e-12."""

    def rhs(t, z):
        c = dmp.coefficients(np.array([t]))
        x, v = z[: dmp.n_dims], z[dmp.n_dims :]
        acc = c.a_start[0] * dmp.x0 + c.a_const[0] - c.beta[0] * x - dmp.D * v + c.gamma[0] * goal
        return np.concatenate([v / dmp.tau, acc / dmp.tau])

    z0 = np.concatenate([dmp.x0, np.zeros(dmp.n_dims)])
    sol = solve_ivp(rhs, (0.0, t_eval[-1]), z0, t_eval=t_eval, rtol=1e-12, atol=1e-14,
                    method="DOP853")
    return sol.y[: dmp.n_dims].T


@pytest.mark.parametrize("formulation", ["original", "bio", "decoupled"])
@pytest.mark.parametrize("K", [150.0, 1000.0])
def test_rk4_is_fourth_order_and_accurate_at_control_rates(formulation, K):
    t = np.linspace(0.0, 1.0, 1001)
    u = t
    y = np.column_stack([0.3 * (10 * u**3 - 15 * u**4 + 6 * u**5), 0.2 * np.sin(np.pi * u) ** 2])
    y[:, 1] += 0.1 * u**3 * (10 - 15 * u + 6 * u**2)
    dmp = DMP.learn(t, y, formulation=formulation, K=K)
    goal = dmp.goal + np.array([0.1, -0.05])
    amplitude = 0.3
    fine = np.arange(2001) * 0.001  # one reference on the finest grid, subsampled below
    reference = reference_solution(dmp, goal, fine)
    errors = {}
    for h, every in ((0.01, 10), (0.004, 4), (0.002, 2), (0.001, 1)):
        t_eval = np.arange(0.0, 2.0 + h / 2, h)
        errors[h] = np.max(np.abs(dmp.rollout(t_eval, goal=goal) - reference[::every])) / amplitude
    # classical RK4 (steps of 2 ms and less are single RK4 steps for K <= 1000): halving h
    # divides the error by ~16 (>= 2^3.5 allows pre-asymptotic slack)
    assert errors[0.002] / errors[0.001] > 2**3.5
    # the accuracy stated in dmp_handover.dmp.integrator (10 ms steps are split in substeps)
    assert errors[0.01] < 1e-4
    assert errors[0.001] < 1e-8

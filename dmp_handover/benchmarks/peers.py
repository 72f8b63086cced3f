"""The peer libraries of the benchmark, driven with the same inputs as ours.

- movement_primitives 0.9.1 (DFKI): ``DMP(n_dims=3, execution_time=1, dt=1 ms,
  n_weights_per_dim=50, int_dt=1 ms)``; learning is ``imitate(T, Y)``; a step is
  ``DMP.step(y, yd, step_function=...)`` with each of its step functions (``rk4``, ``euler``
  in Python, ``rk4-cython``, ``euler-cython`` compiled), the goal set before each step
  (``goal_y``, the attribute ``configure`` sets). Its DMP has no goal-velocity term: the
  moving goal enters as a position only.
- pydmps 0.2 (DeWolf): ``DMPs_discrete(n_dmps=3, n_bfs=50, dt=1 ms)``; ``imitate_path(Y.T)``;
  ``step()`` with ``goal`` set before each step (Euler, one Python loop over dimensions).

Both are optional (the ``bench`` extra): a peer that is not installed is skipped and named in
:func:`missing`.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable

import numpy as np

from dmp_handover.benchmarks.timing import package_version, time_calls

#: Versions the benchmark was written against (the ``bench`` extra pins these).
PINNED = {"movement_primitives": "0.9.1", "pydmps": "0.2"}


def _available(module: str) -> bool:
    try:
        importlib.import_module(module)
    except Exception:  # noqa: BLE001 - a broken install is as good as none here
        return False
    return True


def versions() -> dict[str, str | None]:
    """Installed version of each peer (None: not installed or not importable)."""
    out = {}
    for name, module in (
        ("movement_primitives", "movement_primitives.dmp"),
        ("pydmps", "pydmps.dmp_discrete"),
    ):
        out[name] = package_version(name) if _available(module) else None
    return out


def missing() -> list[str]:
    """The peers that cannot be imported."""
    return [name for name, version in versions().items() if version is None]


# ---------------------------------------------------------------- movement_primitives
def _mp_dmp(data, imitate: bool = True):
    from movement_primitives.dmp import DMP

    dmp = DMP(
        n_dims=3,
        execution_time=float(data.t[-1] - data.t[0]),
        dt=1e-3,
        n_weights_per_dim=50,
        int_dt=1e-3,
    )
    if imitate:
        dmp.imitate(data.t, data.y)
    return dmp


def _mp_step_functions() -> list[str]:
    from movement_primitives.dmp._dmp import DMP_STEP_FUNCTIONS

    return list(DMP_STEP_FUNCTIONS)


def _mp_step_batch(data, steps: int, function: str) -> Callable[[int], np.ndarray]:
    import time

    dmp = _mp_dmp(data)
    goals = list(data.goals[:steps])

    def batch(_round: int) -> np.ndarray:
        dmp.configure(t=0.0, start_y=data.y[0].copy(), start_yd=np.zeros(3), goal_y=goals[0].copy())
        dmp.reset()
        out = np.empty(steps, dtype=np.int64)
        clock = time.perf_counter_ns
        step = dmp.step
        for k in range(steps):
            g = goals[k]
            t0 = clock()
            dmp.goal_y = g
            step(dmp.current_y, dmp.current_yd, step_function=function)
            out[k] = clock() - t0
        return out

    return batch


# ----------------------------------------------------------------------------- pydmps
def _pydmps(data, imitate: bool = True):
    from pydmps.dmp_discrete import DMPs_discrete

    dmp = DMPs_discrete(n_dmps=3, n_bfs=50, dt=1e-3)
    if imitate:
        dmp.imitate_path(y_des=data.y.T.copy())
    return dmp


def _pydmps_step_batch(data, steps: int) -> Callable[[int], np.ndarray]:
    import time

    dmp = _pydmps(data)
    goals = list(data.goals[:steps])

    def batch(_round: int) -> np.ndarray:
        dmp.reset_state()
        out = np.empty(steps, dtype=np.int64)
        clock = time.perf_counter_ns
        step = dmp.step
        for k in range(steps):
            g = goals[k]
            t0 = clock()
            dmp.goal = g
            step()
            out[k] = clock() - t0
        return out

    return batch


# ------------------------------------------------------------------------------ tables
def step_batches(data, steps: int) -> dict[str, Callable[[int], np.ndarray]]:
    """Timed batches of ``steps`` online steps for every installed peer and variant."""
    calls: dict[str, Callable[[int], np.ndarray]] = {}
    if "movement_primitives" not in missing():
        for function in _mp_step_functions():
            calls[f"movement_primitives[{function}]"] = _mp_step_batch(data, steps, function)
    if "pydmps" not in missing():
        calls["pydmps"] = _pydmps_step_batch(data, steps)
    return calls


def learn_batches(data, per_round: int) -> dict[str, Callable[[int], np.ndarray]]:
    """Timed learning from the demonstration: ``imitate`` / ``imitate_path`` (construction
    excluded)."""
    calls: dict[str, Callable[[int], np.ndarray]] = {}
    if "movement_primitives" not in missing():
        mp = _mp_dmp(data, imitate=False)
        calls["movement_primitives[imitate]"] = lambda _r: time_calls(
            lambda: mp.imitate(data.t, data.y), per_round
        )
    if "pydmps" not in missing():
        pd = _pydmps(data, imitate=False)
        y_des = data.y.T.copy()
        calls["pydmps[imitate_path]"] = lambda _r: time_calls(
            lambda: pd.imitate_path(y_des=y_des), max(1, per_round // 4)
        )
    return calls


def rollout_batches(data, steps: int, per_round: int) -> dict[str, Callable[[int], np.ndarray]]:
    """Timed rollouts of ``steps`` steps with the goal set before each, fastest peer steps."""
    calls: dict[str, Callable[[int], np.ndarray]] = {}
    goals = list(data.goals[:steps])
    if "movement_primitives" not in missing():
        mp = _mp_dmp(data)
        functions = _mp_step_functions()
        function = "euler-cython" if "euler-cython" in functions else "euler"

        def mp_rollout() -> None:
            mp.configure(t=0.0, start_y=data.y[0].copy(), start_yd=np.zeros(3))
            mp.reset()
            out = np.empty((steps, 3))
            for k in range(steps):
                mp.goal_y = goals[k]
                out[k] = mp.step(mp.current_y, mp.current_yd, step_function=function)[0]

        calls[f"movement_primitives[{function} x{steps}]"] = lambda _r: time_calls(
            mp_rollout, per_round
        )
    if "pydmps" not in missing():
        pd = _pydmps(data)

        def pd_rollout() -> None:
            pd.reset_state()
            out = np.empty((steps, 3))
            for k in range(steps):
                pd.goal = goals[k]
                out[k] = pd.step()[0]

        calls[f"pydmps[step x{steps}]"] = lambda _r: time_calls(pd_rollout, per_round)
    return calls

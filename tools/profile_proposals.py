"""Measure the performance changes proposed in docs/performance.md, against the code as it is.

Usage: python tools/profile_proposals.py [NAME ...] [--repeats N]

Each proposal is applied here as a patch of this process only (a subclass or a replaced
function; no file is changed), run on the same inputs as the current code, and reported as
current vs proposed (median, p99) with the largest difference of the results, so that the
owner of the module can check the gain and that the results stay identical before adopting it.
Contenders are interleaved (the machine is shared: see docs/performance.md).

Names: nominal_dt, throttled_log, basis_cache, learn_dposv, step_rows.
"""

from __future__ import annotations

import argparse
import functools
import os
import sys
import time

import numpy as np

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

from dmp_handover.benchmarks import core, ros
from dmp_handover.benchmarks.timing import Stats, interleaved, time_calls


def _show(title: str, samples: dict[str, np.ndarray], unit: str, difference: float | None):
    print(f"== {title}")
    for name, s in samples.items():
        st = Stats.of_ns(s, unit)
        print(f"   {name:10s} median {st.median:10.3f} {unit}   p99 {st.p99:10.3f} {unit}")
    cur = np.median(samples["current"])
    new = np.median(samples["proposed"])
    print(f"   gain: {cur / new:.2f}x on the median", end="")
    print(f"; largest difference of the results {difference:.3g}" if difference is not None else "")


# -------------------------------------------------------------------- dmp_node: nominal dt
def _nominal_dt_node_class():
    """DmpNode stepping the DMP by the nominal period when the interval is within 1.5 periods."""
    from dmp_handover.nodes.dmp_node import DmpNode

    class NominalDtNode(DmpNode):
        def start_motion(self, reason: str):
            ok, message = super().start_motion(reason)
            if ok:
                step, period = self._integrator.step, self._period_s
                self._dmp.step_table(period)

                def nominal(dt, goal, goal_velocity=None):
                    return step(period if dt < 1.5 * period else dt, goal, goal_velocity)

                self._integrator.step = nominal
            return ok, message

    return NominalDtNode


def proposal_nominal_dt(repeats: int) -> None:
    """dmp_node: step by the nominal period (the table) instead of the measured interval."""
    cycles = 300 * repeats
    samples: dict[str, list] = {"current": [], "proposed": []}
    parts: dict[str, list] = {"current": [], "proposed": []}
    for _ in range(3):
        for name, cls in (("current", None), ("proposed", _nominal_dt_node_class())):
            r = ros.direct_cycles(cycles, 500.0, 5e-5, node_class=cls, breakdown=True)
            samples[name].append(r["median"])
            parts[name].append(r["parts_us"]["dmp_step"]["median"])
    print("== nominal_dt: dmp_node control callback, 500 Hz, 50 us period jitter (median of 3)")
    for name in samples:
        print(f"   {name:10s} cycle median {np.median(samples[name]):8.1f} us, of which "
              f"DMP step {np.median(parts[name]):8.1f} us")  # fmt: skip


# --------------------------------------------------------------------- throttled logging
def proposal_throttled_log(repeats: int) -> None:
    """A local throttle in front of rclpy's logger, vs rclpy's own throttle (suppressed call)."""
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node

    context = Context()
    rclpy.init(context=context, domain_id=ros.bench_domain_id())
    node = Node("throttle_probe", context=context)
    logger = node.get_logger()
    logger.warning("probe: first message (logged)", throttle_duration_sec=3600.0)
    last = [time.monotonic()]

    def current() -> None:
        logger.warning("probe: suppressed", throttle_duration_sec=3600.0)

    def proposed() -> None:
        now = time.monotonic()
        if now - last[0] >= 3600.0:
            last[0] = now
            logger.warning("probe: suppressed")

    samples = interleaved(
        {"current": lambda _r: time_calls(current, 50 * repeats),
         "proposed": lambda _r: time_calls(proposed, 50 * repeats)}, 4)  # fmt: skip
    node.destroy_node()
    rclpy.try_shutdown(context=context)
    _show("throttled_log: one suppressed throttled warning", samples, "us", None)


# --------------------------------------------------------------------------- basis cache
def proposal_basis_cache(repeats: int) -> None:
    """DMP.basis built once (a cached property) instead of on every coefficients() call."""
    from dmp_handover.dmp import model

    data = core.inputs()
    t = np.arange(1000) * core.DT_S
    goals = data.goals[:1000].copy()
    original = model.DMP.basis
    cached = functools.cached_property(original.fget)
    cached.__set_name__(model.DMP, "basis")

    def with_basis(prop, fn):
        model.DMP.basis = prop
        try:
            return fn()
        finally:
            model.DMP.basis = original

    current_dmp = core.learn_ours(data)
    proposed_dmp = with_basis(cached, lambda: core.learn_ours(data))

    def current() -> np.ndarray:
        return current_dmp.rollout(t, goal=goals)

    def proposed() -> np.ndarray:
        return proposed_dmp.rollout(t, goal=goals)

    samples = interleaved(
        {"current": lambda _r: time_calls(current, 20 * repeats),
         "proposed": lambda _r: with_basis(cached, lambda: time_calls(proposed, 20 * repeats))},
        4,
    )  # fmt: skip
    diff = float(np.max(np.abs(current() - with_basis(cached, proposed))))
    _show("basis_cache: DMP.rollout, 1000 steps, moving goal", samples, "ms", diff)


# ----------------------------------------------------------------------------- learn
def _fit_forcing_weights_dposv(basis, s, multiplier, target, regularization=1e-10):
    """learning.fit_forcing_weights with LAPACK dposv (no condition estimate) on the Gram."""
    from scipy.linalg import lapack

    phi = basis.normalised(s)
    n_dims = target.shape[1]
    n = basis.n_basis
    weights = np.empty((n_dims, n))
    for j in range(n_dims):
        design = phi * multiplier[:, j : j + 1]
        gram = design.T @ design
        ridge = regularization * (np.trace(gram) / n) + 1e-300
        gram.flat[:: n + 1] += ridge
        _, w, info = lapack.dposv(gram, design.T @ target[:, j])
        if info != 0:
            raise np.linalg.LinAlgError(f"dposv failed (info={info})")
        weights[j] = w
    return weights


def proposal_learn_dposv(repeats: int) -> None:
    """DMP.learn with the weights solved by LAPACK dposv instead of scipy.linalg.solve."""
    from dmp_handover.dmp import learning, model

    data = core.inputs()
    original = model.fit_forcing_weights if hasattr(model, "fit_forcing_weights") else None
    target_module = model if original is not None else learning
    original = original or learning.fit_forcing_weights

    def run_with(fn):
        def batch(_r):
            target_module.fit_forcing_weights = fn
            try:
                return time_calls(lambda: core.learn_ours(data), 10 * repeats)
            finally:
                target_module.fit_forcing_weights = original

        return batch

    samples = interleaved({"current": run_with(original),
                           "proposed": run_with(_fit_forcing_weights_dposv)}, 4)  # fmt: skip
    w_current = core.learn_ours(data).weights
    target_module.fit_forcing_weights = _fit_forcing_weights_dposv
    try:
        w_proposed = core.learn_ours(data).weights
    finally:
        target_module.fit_forcing_weights = original
    diff = float(np.max(np.abs(w_current - w_proposed)) / np.max(np.abs(w_current)))
    _show("learn_dposv: DMP.learn, 1000 samples, 50 basis (difference: relative, weights)",
          samples, "ms", diff)  # fmt: skip


# --------------------------------------------------------------------------- step rows
def proposal_step_rows(repeats: int) -> None:
    """DMPIntegrator: the fixed-dt table converted to lists once per DMP, not in 64-row chunks."""
    from dmp_handover.dmp import integrator

    data = core.inputs()
    dmp = core.learn_ours(data)
    table = dmp.step_table(core.DT_S)
    rows = table.tolist()

    class WholeTable(integrator.DMPIntegrator):
        def _next_row(self, dt):
            if dt == self._fixed_dt and self._table is not None and self._steps < len(rows):
                self._chunk, self._chunk_start = rows, 0
                return rows[self._steps]
            return super()._next_row(dt)

    goals, velocities = list(data.goals), list(data.goal_velocities)

    def batch(cls):
        def run(_r):
            out = []
            for _ in range(repeats):
                it = dmp.start(goal=goals[0])
                it.__class__ = cls
                out.append(time_calls_steps(it, goals, velocities))
            return np.concatenate(out)

        return run

    def time_calls_steps(it, goals, velocities):
        out = np.empty(len(goals), dtype=np.int64)
        clock = time.perf_counter_ns
        step = it.step
        for k in range(len(goals)):
            g, v = goals[k], velocities[k]
            t0 = clock()
            step(core.DT_S, g, v)
            out[k] = clock() - t0
        return out

    a = dmp.start(goal=goals[0])
    b = dmp.start(goal=goals[0])
    b.__class__ = WholeTable
    diff = 0.0
    for k in range(len(goals)):
        x_current = a.step(core.DT_S, goals[k], velocities[k])
        x_proposed = b.step(core.DT_S, goals[k], velocities[k])
        diff = max(diff, float(np.max(np.abs(x_current - x_proposed))))
    samples = interleaved({"current": batch(integrator.DMPIntegrator),
                           "proposed": batch(WholeTable)}, 4)  # fmt: skip
    _show("step_rows: DMPIntegrator.step, 2000-step motions", samples, "us", diff)


PROPOSALS = {
    "nominal_dt": proposal_nominal_dt, "throttled_log": proposal_throttled_log,
    "basis_cache": proposal_basis_cache, "learn_dposv": proposal_learn_dposv,
    "step_rows": proposal_step_rows,
}  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", metavar="NAME", help=", ".join(PROPOSALS))
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    unknown = [n for n in args.names if n not in PROPOSALS]
    if unknown:
        parser.error(f"unknown {unknown}; choose from {', '.join(PROPOSALS)}")
    args.names = args.names or list(PROPOSALS)
    print(f"load average {os.getloadavg()}", file=sys.stderr)
    for name in args.names:
        PROPOSALS[name](args.repeats)


if __name__ == "__main__":
    main()

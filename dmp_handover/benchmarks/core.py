"""Benchmarks of the DMP core and the IK, against movement_primitives and pydmps.

Same inputs for every library: a 3-D demonstration of 1000 samples over 1 s, 50 basis
functions, dt = 1 ms. The demonstration is a minimum-jerk reach of 0.43 m with a sideways bow
(the shape of a handover reach); the moving goal is that reach's end point circling at 0.5 Hz
with a 5 cm radius and bobbing vertically, about 0.16 m/s (a hand hesitating near the exchange).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from dmp_handover.benchmarks import peers
from dmp_handover.benchmarks.timing import Stats, interleaved, time_calls

#: The common inputs.
N_SAMPLES = 1000
DURATION_S = 1.0
N_BASIS = 50
DT_S = 1e-3
#: Our DMP: the paper's decoupled formulation with the goal-velocity term of eq 11 (kv = D).
FORMULATION = "decoupled"
STIFFNESS = 150.0
#: Steps per timed motion (2 tau: the reach and a second of tracking the goal after it).
MOTION_STEPS = 2000
#: IK: the control period of dmp_node (500 Hz), the path of tools/ik_timing.py.
IK_DT_S = 0.002


@dataclass(frozen=True)
class Inputs:
    """The demonstration and the moving goal shared by all contenders."""

    t: np.ndarray  # (1000,) s
    y: np.ndarray  # (1000, 3) m
    goals: np.ndarray  # (MOTION_STEPS, 3) m, the goal at each step
    goal_velocities: np.ndarray  # (MOTION_STEPS, 3) m/s


def inputs() -> Inputs:
    """The common demonstration (1000 samples over 1 s) and moving goal (dt = 1 ms)."""
    t = np.linspace(0.0, DURATION_S, N_SAMPLES)
    u = t / DURATION_S
    s = 10 * u**3 - 15 * u**4 + 6 * u**5  # minimum jerk
    start = np.array([0.30, -0.05, -0.50])
    end = np.array([0.62, 0.15, -0.28])
    bow = 0.04 * np.sin(np.pi * u)[:, None] * np.array([0.0, 1.0, 0.5])
    y = start + s[:, None] * (end - start) + bow
    steps = np.arange(MOTION_STEPS) * DT_S
    w = 2 * math.pi * 0.5
    offset = (
        np.stack([np.cos(w * steps) - 1.0, np.sin(w * steps), 0.4 * np.sin(2 * w * steps)], axis=1)
        * 0.05
    )
    velocity = (
        np.stack([-np.sin(w * steps), np.cos(w * steps), 0.8 * np.cos(2 * w * steps)], axis=1)
        * 0.05
        * w
    )
    return Inputs(t, y, end + offset, velocity)


def learn_ours(data: Inputs):
    """Our DMP of the demonstration: decoupled, kv = D (eq 11)."""
    from dmp_handover.dmp import DMP

    D = 2.0 * math.sqrt(STIFFNESS)
    return DMP.learn(data.t, data.y, formulation=FORMULATION, n_basis=N_BASIS, K=STIFFNESS, kv=D)


# ------------------------------------------------------------------------------- step
def _ours_step_batch(dmp, data: Inputs, steps: int) -> Callable[[int], np.ndarray]:
    goals = list(data.goals[:steps])
    velocities = list(data.goal_velocities[:steps])
    dmp.step_table(DT_S)  # what dmp_node does when it configures its loop

    def batch(_round: int) -> np.ndarray:
        it = dmp.start(goal=goals[0])
        step = it.step
        out = np.empty(steps, dtype=np.int64)
        clock = _clock()
        for k in range(steps):
            g, v = goals[k], velocities[k]
            t0 = clock()
            step(DT_S, g, v)
            out[k] = clock() - t0
        return out

    return batch


def _clock():
    import time

    return time.perf_counter_ns


def bench_step(data: Inputs, rounds: int, steps: int = MOTION_STEPS) -> dict:
    """``dmp_step_us``: one online step of the 3-D DMP with kv and a moving goal.

    Our ``DMPIntegrator.step(dt, goal, goal_velocity)`` against each step function of
    movement_primitives' ``DMP.step`` (the goal set before each step, as its API wants) and
    pydmps' ``DMPs_discrete.step``, interleaved in ``rounds`` motions of ``steps`` steps.
    """
    dmp = learn_ours(data)
    calls: dict[str, Callable[[int], np.ndarray]] = {"ours": _ours_step_batch(dmp, data, steps)}
    calls.update(peers.step_batches(data, steps))
    samples = interleaved(calls, rounds)
    result = {name: Stats.of_ns(s, "us").as_dict() for name, s in samples.items()}
    return _with_peer_summary(result, "movement_primitives")


def _with_peer_summary(result: dict, key: str) -> dict:
    """Name the fastest variant of each peer (by median) and its ratio to ours.

    ``ratio`` is the issue's figure (median over median); ``ratio_min`` compares the fastest
    call of each, an estimate for an idle machine (on a shared one the medians of the
    BLAS-heavy peers suffer most from the other processes).
    """
    ours = result["ours"]["median"]
    ours_min = result["ours"]["min"]
    summary: dict[str, dict] = {}
    for peer in ("movement_primitives", "pydmps"):
        variants = {n: r for n, r in result.items() if n.startswith(peer)}
        if not variants:
            continue
        name, best = min(variants.items(), key=lambda kv: kv[1]["median"])
        summary[peer] = {
            "fastest": name,
            "median": best["median"],
            "p99": best["p99"],
            "min": best["min"],
            "ratio": round(best["median"] / ours, 2) if ours else None,
            "ratio_min": round(best["min"] / ours_min, 2) if ours_min else None,
        }
    return {"contenders": result, "peers": summary}


# ------------------------------------------------------------------------------ learn
def bench_learn(data: Inputs, rounds: int, per_round: int) -> dict:
    """``dmp_learn_ms``: learning from the demonstration (ours, mp ``imitate``, pydmps)."""
    from dmp_handover.dmp import DMP

    D = 2.0 * math.sqrt(STIFFNESS)
    t, y = data.t, data.y

    def ours(_round: int) -> np.ndarray:
        return time_calls(
            lambda: DMP.learn(t, y, formulation=FORMULATION, n_basis=N_BASIS, K=STIFFNESS, kv=D),
            per_round,
        )

    calls: dict[str, Callable[[int], np.ndarray]] = {"ours": ours}
    calls.update(peers.learn_batches(data, per_round))
    samples = interleaved(calls, rounds)
    result = {name: Stats.of_ns(s, "ms").as_dict() for name, s in samples.items()}
    return _with_peer_summary(result, "movement_primitives")


# ---------------------------------------------------------------------------- rollout
def bench_rollout(data: Inputs, rounds: int, per_round: int) -> dict:
    """``rollout_1000_ms``: 1000 steps with a time-varying goal.

    Ours is ``DMP.rollout(t, goal=(1000, 3))``; the peers have no rollout with a goal that
    moves, so theirs is the loop of 1000 of their fastest steps with the goal set before each
    (the time-varying rollout a user of theirs would write).
    """
    dmp = learn_ours(data)
    t_eval = np.arange(1000) * DT_S
    goals = data.goals[:1000].copy()

    def ours(_round: int) -> np.ndarray:
        return time_calls(lambda: dmp.rollout(t_eval, goal=goals), per_round)

    calls: dict[str, Callable[[int], np.ndarray]] = {"ours": ours}
    calls.update(peers.rollout_batches(data, 1000, per_round))
    samples = interleaved(calls, rounds)
    result = {name: Stats.of_ns(s, "ms").as_dict() for name, s in samples.items()}
    return _with_peer_summary(result, "movement_primitives")


# --------------------------------------------------------------------------------- IK
def ik_path(kinematics, calls: int) -> np.ndarray:
    """Targets of a handover-like path (to a point in front and back in 2.4 s), at 500 Hz."""
    start = kinematics.forward(kinematics.ready_posture())[:3, 3]
    goal = np.array([0.55, 0.15, -0.3])
    i = np.arange(calls)
    s = 0.5 - 0.5 * np.cos(2 * np.pi * i * IK_DT_S / 2.4)
    return start + s[:, None] * (goal - start)


def bench_ik(calls: int) -> dict:
    """``ik_step_us``: one warm-started ``LwrKinematics.solve`` per control cycle (500 Hz).

    Three tasks: ``position`` only, ``palm`` (the palm normal toward the partner) and ``full``
    (the handover rotation); the bench quotes the one dmp_node runs by default.
    The worst position error along the path shows the warm-started loop keeps up.
    """
    from dmp_handover.kinematics import LwrKinematics

    k = LwrKinematics()
    partner = np.array([1.0, 0.0, 0.0])
    modes = {
        "palm": {"palm_normal": partner},
        "position": {},
        "full": {"rotation": k.handover_rotation(partner)},
    }
    targets = list(ik_path(k, calls))
    bound = k.velocity_limit * IK_DT_S
    out: dict[str, dict] = {}
    clock = _clock()
    for name, task in modes.items():
        q = k.ready_posture()
        for target in targets[:200]:  # warm-up
            q = k.solve(target, q, max_joint_step=bound, **task).q
        q = k.ready_posture()
        times = np.empty(calls, dtype=np.int64)
        worst = 0.0
        solve = k.solve
        for i, target in enumerate(targets):
            t0 = clock()
            result = solve(target, q, max_joint_step=bound, **task)
            times[i] = clock() - t0
            q = result.q
            worst = max(worst, result.position_error_m)
        out[name] = {**Stats.of_ns(times, "us").as_dict(), "max_error_mm": round(worst * 1e3, 3)}
    return out

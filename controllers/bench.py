"""Measurements of the control stack, for ``forceu bench`` and docs/control.md. Each function returns a dict.

* :func:`force_step_response` — a force set-point step on a body type's tissue (rise time 10–90 %, overshoot,
  steady-state error), the probe held still on the skin;
* :func:`sliding_force_rmse` — the force error while the probe slides along the body at 1 cm/s;
* :func:`qp_tick_us` — one tick of the QP admittance controller (Pinocchio FK + Jacobian, admittance, QP
  build and DAQP solve), and its parts;
* :func:`ruckig_replan_us` — one ruckig replanning (a new chunk's target from the current state);
* :func:`control_bench` — all of them, over the three body types and both force controllers.

The physics runs on bare subjects of each body type (the default skin shape and tissue law; no anatomy).
"""

from __future__ import annotations

import math
import time
from types import SimpleNamespace
from typing import Any

import numpy as np

from controllers import make_controller
from controllers.base import Reference
from controllers.smoothing import ChunkSmoother
from twin.body import skin_pose
from twin.contact import bare_subject
from twin.spec import BODY_TYPES, DEFAULT_FORCE_SETPOINT_N, POLICY_HZ, SIM_HZ, chunk_waypoints

FORCE_CONTROLLERS = ("hybrid", "admittance")


def _world(body_type: str, x_m: float, angle_rad: float, force_n: float, seed: int):
    from twin.world import ScannerWorld

    world = ScannerWorld()
    subject = bare_subject(body_type)
    world.reset(seed=seed, subject=subject, breathing="none")
    world.place_probe(skin_pose(subject.shape, x_m, angle_rad), force_n)
    return world


def force_step_response(controller: str = "hybrid", body_type: str = "normal", from_n: float = 2.0,
                        to_n: float = 6.0, hold_s: float = 0.5, duration_s: float = 2.0, seed: int = 0) -> dict:
    """Step the force target from ``from_n`` to ``to_n`` with the probe still on the skin.

    Returns:
        ``rise_time_s`` (10–90 % of the step), ``overshoot_pct``, ``steady_state_error_n`` (mean of the last 0.5 s
        of the true tissue force minus the target), ``steady_state_std_n``, ``settling_time_s`` (into ±5 % of the
        step for good); forces are the tissue's true normal force (the sensor adds 0.1 N noise).
    """
    world = _world(body_type, 0.0, 0.2, from_n, seed)
    try:
        low = make_controller(controller, world.kin)
        state = world.robot_state()
        low.reset(state)
        T_hold = state.T_base_probe.copy()
        n_hold, n_total = int(hold_s * SIM_HZ), int((hold_s + duration_s) * SIM_HZ)
        force = np.empty(n_total)
        for i in range(n_total):
            target = from_n if i < n_hold else to_n
            cmd, _ = low.compute(state, Reference(T_hold, np.zeros(6), target))
            world.command(q=cmd.q, qd=cmd.qd)
            world.step(1)
            state = world.robot_state()
            force[i] = world.contact.normal_force_n
    finally:
        world.close()
    f, step = force[n_hold:], to_n - from_n
    rel = (f - from_n) / step
    i10, i90 = int(np.argmax(rel >= 0.1)), int(np.argmax(rel >= 0.9))
    outside = np.nonzero(np.abs(f - to_n) > 0.05 * abs(step))[0]
    tail = f[-int(0.5 * SIM_HZ):]
    return {"controller": controller, "body_type": body_type, "from_n": from_n, "to_n": to_n,
            "rise_time_s": (i90 - i10) / SIM_HZ if rel.max() >= 0.9 else None,
            "overshoot_pct": float(max(0.0, (f.max() - to_n) / step * 100.0)),
            "steady_state_error_n": float(tail.mean() - to_n), "steady_state_std_n": float(tail.std()),
            "settling_time_s": float((outside[-1] + 1) / SIM_HZ) if outside.size else 0.0}


def sliding_force_rmse(controller: str = "hybrid", body_type: str = "normal", speed_m_s: float = 0.01,
                       distance_m: float = 0.06, setpoint_n: float = DEFAULT_FORCE_SETPOINT_N,
                       seed: int = 0) -> dict:
    """Slide the probe cranially along the body at ``speed_m_s`` holding ``setpoint_n``; force error statistics.

    The probe starts in contact at the set-point 3 cm caudal of the umbilicus, 0.15 rad off the mid-line; the
    reference (one chunk through the ruckig smoother) moves along the probe's x axis, orientation fixed, so the
    skin's curvature and the gel friction disturb the force. Statistics over the constant-speed part.

    Returns:
        ``rmse_n`` (true tissue force), ``rmse_measured_n`` (FT reading), ``mean_n``, ``max_abs_error_n``.
    """
    world = _world(body_type, -0.03, 0.15, setpoint_n, seed)
    try:
        low = make_controller(controller, world.kin)
        state = world.robot_state()
        low.reset(state)
        smoother = ChunkSmoother()
        smoother.reset(state.T_base_probe, state.t_s)
        steps = int(round(distance_m / speed_m_s * POLICY_HZ))
        actions = np.zeros((steps, 6))
        actions[:, 0] = speed_m_s / POLICY_HZ
        smoother.set_chunk(chunk_waypoints(state.T_base_probe, actions), state.t_s, np.full(steps, setpoint_n))
        n = int((steps / POLICY_HZ + 0.3) * SIM_HZ)
        true_f, meas_f, v = np.empty(n), np.empty(n), np.empty(n)
        for i in range(n):
            ref = smoother.step()
            cmd, _ = low.compute(state, ref)
            world.command(q=cmd.q, qd=cmd.qd)
            world.step(1)
            state = world.robot_state()
            true_f[i], meas_f[i] = world.contact.normal_force_n, state.normal_force_n
            v[i] = float(np.linalg.norm(ref.twist[:3]))
    finally:
        world.close()
    sliding = v > 0.9 * speed_m_s
    err, err_meas = true_f[sliding] - setpoint_n, meas_f[sliding] - setpoint_n
    return {"controller": controller, "body_type": body_type, "speed_m_s": speed_m_s,
            "sliding_s": float(np.count_nonzero(sliding) / SIM_HZ),
            "rmse_n": float(math.sqrt(np.mean(err ** 2))), "rmse_measured_n": float(math.sqrt(np.mean(err_meas ** 2))),
            "mean_n": float(true_f[sliding].mean()), "max_abs_error_n": float(np.abs(err).max())}


def _timed(fn, n: int) -> np.ndarray:
    """(2, n) wall and CPU (this thread's) time of n calls [µs]. On a shared machine the wall time includes
    the time the process waits for a core; the CPU time does not."""
    out = np.empty((2, n))
    wall, cpu = time.perf_counter, time.thread_time
    for i in range(n):
        c, t = cpu(), wall()
        fn()
        out[0, i], out[1, i] = wall() - t, cpu() - c
    return out * 1e6


def _summary(us: np.ndarray) -> dict:
    us = np.atleast_2d(us)
    out = {"median_us": float(np.median(us[0])), "p90_us": float(np.percentile(us[0], 90)),
           "min_us": float(us[0].min())}
    if len(us) > 1:
        out["cpu_median_us"] = float(np.median(us[1]))
    return out


def qp_tick_setup(seed: int = 0):
    """(tick, kinematics, states, controller, generator) of the QP admittance tick benchmark: 64 random
    configurations near HOME with random force readings, ``tick()`` computing the next one's command. Shared by
    :func:`qp_tick_us` and the instruction counts of ``controllers.callgrind`` (phase ``qp``)."""
    from controllers.admittance import AdmittanceController
    from twin.kinematics import HOME_Q, RobotKinematics

    rng = np.random.default_rng(seed)
    kin = RobotKinematics()
    states = []
    for _ in range(64):
        q = HOME_Q + rng.normal(0.0, 0.1, 6)
        states.append(SimpleNamespace(q=q, qd=np.zeros(6), t_s=0.0, T_base_probe=kin.forward(q),
                                      wrench=np.array([*rng.normal(0, 0.2, 2), -rng.uniform(2, 8), 0, 0, 0]),
                                      normal_force_n=0.0))
    for s in states:
        s.normal_force_n = float(-s.wrench[2])
    ctrl = AdmittanceController(kin)
    ctrl.reset(states[0])
    refs = [Reference(s.T_base_probe, np.zeros(6), 5.0) for s in states]
    k = iter(range(10 ** 9))

    def tick():
        i = next(k) % 64
        ctrl.compute(states[i], refs[i])

    return tick, kin, states, ctrl, rng


def qp_tick_us(n: int = 5000, seed: int = 0) -> dict:
    """Wall time of one QP admittance tick (Pinocchio FK + Jacobian, admittance, QP build, DAQP) and parts.

    Random configurations near HOME and random force readings; the QP is the controller's default (joint
    position, joint speed and force limits). ``osqp`` (through qpsolvers) is timed on fewer ticks.
    """
    from controllers.limits import QPContext
    from controllers.qp import build_velocity_qp, solve_velocity_qp

    tick, kin, states, ctrl, rng = qp_tick_setup(seed)
    tick_us = _timed(tick, n)
    T, J = kin.forward_and_jacobian(states[0].q)
    ctx = QPContext(states[0].q, J, T[:3, :3], 5.0, 0.002)
    twist = rng.normal(0, 0.01, 6)
    problem = build_velocity_qp(J, twist, ctx, ctrl.limits)
    out = {"tick": _summary(tick_us),
           "pinocchio_fk_jacobian": _summary(_timed(lambda: kin.forward_and_jacobian(states[0].q, memo=False), n)),
           "qp_build": _summary(_timed(lambda: build_velocity_qp(J, twist, ctx, ctrl.limits), n)),
           "qp_solve_daqp": _summary(_timed(lambda: solve_velocity_qp(problem, "daqp"), n)),
           "qp_solve_qpsolvers_daqp": _summary(_timed(lambda: solve_velocity_qp(problem, "qpsolvers:daqp"), n)),
           "qp_solve_qpsolvers_osqp": _summary(_timed(lambda: solve_velocity_qp(problem, "osqp"), max(20, n // 50)))}
    out["median_us"] = out["tick"]["median_us"]
    return out


def ruckig_replan_us(n: int = 2000, horizon: int = 10, seed: int = 0) -> dict:
    """Wall time of the smoother tick that replans (a new chunk from the current moving state) [µs].

    Also reports ruckig's own calculation time (C++) and the tick without replanning (sampling only).
    """
    from twin.kinematics import HOME_Q, RobotKinematics

    rng = np.random.default_rng(seed)
    smoother = ChunkSmoother()
    T = RobotKinematics().forward(HOME_Q)
    smoother.reset(T, 0.0)
    t, plain = 0.0, []
    for _ in range(n):
        actions = rng.normal(0.0, 1.0, (horizon, 6)) * np.array([0.001] * 3 + [0.005] * 3)
        smoother.set_chunk(chunk_waypoints(smoother.reference().T_base_probe, actions), t)
        for i in range(8):
            t0 = time.perf_counter()
            smoother.step()
            if i:
                plain.append(time.perf_counter() - t0)
        t += 8 / SIM_HZ
    replan = np.asarray(smoother.replan_us)
    calc = np.asarray(smoother.calculation_us)
    return {"replan": _summary(replan), "median_us": float(np.median(replan)),
            "ruckig_calculation_median_us": float(np.median(calc)),
            "sample_tick": _summary(np.asarray(plain) * 1e6), "errors": smoother.errors}


def _cpu_load() -> float:
    """1-minute load average per core (how busy the machine was while timing; 0 where unknown)."""
    import os

    try:
        return os.getloadavg()[0] / (os.cpu_count() or 1)
    except OSError:
        return 0.0


def control_bench(body_types: tuple[str, ...] = BODY_TYPES, controllers: tuple[str, ...] = FORCE_CONTROLLERS,
                  timing_ticks: int = 5000) -> dict[str, Any]:
    """Every measurement above: step response and sliding RMSE per controller and body type, timings."""
    out: dict[str, Any] = {"step_response": [], "sliding": []}
    for controller in controllers:
        for body_type in body_types:
            out["step_response"].append(force_step_response(controller, body_type))
            out["sliding"].append(sliding_force_rmse(controller, body_type))
    out["load_per_core"] = _cpu_load()
    out["qp_tick"] = qp_tick_us(timing_ticks)
    out["ruckig_replan"] = ruckig_replan_us(max(200, timing_ticks // 5))
    return out


def run_all(timing_ticks: int = 5000) -> dict[str, float]:
    """``forceu bench`` section ``control``: :func:`control_bench` as flat figures (names carry the units)."""
    full = control_bench(timing_ticks=timing_ticks)
    out: dict[str, float] = {}
    for r in full["step_response"]:
        key = f"{r['controller']}_{r['body_type']}"
        out[f"{key}_step_rise_s"] = r["rise_time_s"] if r["rise_time_s"] is not None else float("nan")
        out[f"{key}_step_overshoot_pct"] = r["overshoot_pct"]
        out[f"{key}_step_sse_n"] = r["steady_state_error_n"]
    for r in full["sliding"]:
        out[f"{r['controller']}_{r['body_type']}_slide_rmse_n"] = r["rmse_n"]
        out[f"{r['controller']}_{r['body_type']}_slide_rmse_measured_n"] = r["rmse_measured_n"]
    qp, rk = full["qp_tick"], full["ruckig_replan"]
    out.update({"qp_admittance_tick_median_us": qp["tick"]["median_us"],
                "qp_admittance_tick_cpu_median_us": qp["tick"]["cpu_median_us"],
                "qp_admittance_tick_p90_us": qp["tick"]["p90_us"],
                "pinocchio_fk_jacobian_median_us": qp["pinocchio_fk_jacobian"]["median_us"],
                "qp_build_median_us": qp["qp_build"]["median_us"],
                "qp_solve_daqp_median_us": qp["qp_solve_daqp"]["median_us"],
                "qp_solve_qpsolvers_daqp_median_us": qp["qp_solve_qpsolvers_daqp"]["median_us"],
                "qp_solve_qpsolvers_osqp_median_us": qp["qp_solve_qpsolvers_osqp"]["median_us"],
                "ruckig_replan_median_us": rk["median_us"],
                "ruckig_calculation_median_us": rk["ruckig_calculation_median_us"],
                "smoother_sample_tick_median_us": rk["sample_tick"]["median_us"],
                "load_per_core": full["load_per_core"]})
    return out

"""The safety supervisor's side of its compiled checks (``FORCEU_TICK=compiled``): the parameter and state arrays
of a ``controllers.safety.SafetySupervisor``, which supervisors the kernels apply to (:func:`eligible`), the two
calls a tick (:func:`force_checks`, :func:`decision`, each one kernel call with its matrix-vector products) and the
write-back of the compiled state into the Python objects (:func:`sync_python`). The kernels are
``controllers.fast_safety_kernels`` (their module docstring says what each reproduces: the decisions bit for bit,
the values to about 1e-16 relative since the products moved in), the arrays' layouts
``controllers.fast_safety_layout``."""

from __future__ import annotations

import math

import numpy as np

from controllers import ft_monitor as _ftm
from controllers.fast_safety_decide import decide, stoppable_speed  # noqa: F401 (re-export)
from controllers.fast_safety_kernels import force_checks_tick
from controllers.fast_safety_layout import (C_CONTACT, C_HAS, C_RAW, FAULTS, F_ABS_D2, F_EXCESS, F_HAS_PREV, F_HAS_STEP,
                                            F_NS, F_OFF, F_OFFN, F_PREV, F_S, F_STEP, H_ENG, H_INT, I_N, I_V, L_FORCE,
                                            L_HAS, L_P, L_TICK, L_V, M_ABS_D2, M_CHANGES, M_FRESH, M_HAS_LAST,
                                            M_HAS_STEP, M_LAST, M_NS, M_S, M_SAME_ALL, M_SAME_AXIS, M_STEP, M_TICK,
                                            PARAM_SIZE, P_ACCEL, P_DAMP, P_DT, P_FLIM, P_FL_NOISE, P_FL_SIGMAS,
                                            P_HAS_HELD, P_H_MAXB, P_JOINT_SPEED, P_KB, P_KRATE, P_MASS, P_PROBE_SPEED,
                                            P_R, P_RATE_FROM, P_RATE_STOP, P_REACH, P_REACT, P_RECOVERY, P_SCALE,
                                            P_SOFT, P_TOUCH, STATE_SIZE, S_CAP, S_MAG, S_SPEED)
from controllers.flange_watch import _ABS_TO_SIGMA
from twin.fast import writable


def params(sup) -> np.ndarray:
    """The kernels' parameter vector of a ``SafetySupervisor`` (its limits, tool, flange and governor)."""
    lim, tb, fl, held = sup.limits, sup.limits.tissue, sup._flange_watch.limits, sup._held
    inertia = sup._tool_inertia
    p = np.zeros(PARAM_SIZE)
    p[P_MASS], p[P_R:P_R + 3], p[P_DT] = inertia.mass, inertia._r, sup.dt
    p[P_TOUCH], p[P_RATE_FROM], p[P_RATE_STOP] = lim.touch_force_n, lim.force_rate_from_n, lim.force_rate_stop_n_per_s
    p[P_SCALE], p[P_KRATE], p[P_DAMP], p[P_REACT], p[P_FLIM] = (tb.scale_n, tb.rate_per_m, tb.damping_s_per_m,
                                                                 tb.reaction_s, tb.force_limit_n)
    p[P_FL_SIGMAS:P_FL_NOISE + 1] = (fl.sigmas, fl.min_excess_n, fl.rate_allowance_n_per_s, fl.from_n, fl.touch_n,
                                     fl.hard_force_n, fl.average_ticks, fl.offset_samples, fl.live_samples,
                                     fl.noise_ticks)
    if held is not None:
        h = held.limits
        p[P_HAS_HELD:P_H_MAXB + 1] = (1.0, held.limit_n, h.ramp_n, h.release_n, h.approach_m_s_per_n,
                                      h.backoff_m_s_per_n, h.integral_m_s2_per_n, h.max_backoff_m_s)
    p[P_ACCEL], p[P_RECOVERY], p[P_SOFT], p[P_KB] = (lim.contact_accel_m_s2, lim.entry_recovery_m_s2,
                                                     lim.soft_force_n, lim.soft_barrier_m_s_per_n)
    p[P_REACH], p[P_PROBE_SPEED], p[P_JOINT_SPEED] = lim.reach_margin_m, lim.probe_speed_m_s, lim.joint_speed_rad_s
    if tb.stiffness_n_per_m(0.0) != tb.rate_per_m * tb.scale_n:  # a TissueBound of another law: not this kernel's
        raise ValueError("the compiled supervisor needs controllers.tissue_bound.TissueBound's law")
    return p


def new_state(sup) -> np.ndarray:
    """A reset state array (``sup.reset``'s Python state in the layout of the module docstring)."""
    from controllers.flange_watch import DATASHEET_SIGMA_N

    s = np.zeros(STATE_SIZE)
    s[M_ABS_D2] = _ftm.NOMINAL_ABS_SECOND_DIFF_N
    s[F_ABS_D2] = DATASHEET_SIGMA_N / _ABS_TO_SIGMA
    s[S_MAG], s[S_SPEED], s[S_CAP] = math.nan, 0.0, math.inf
    return s


def eligible(sup, ref: dict) -> bool:
    """Whether the kernels do what ``sup``'s Python would: the default checks (the F/T monitor, the flange channel,
    the tool's inertia, the stock tissue bound), none of the methods in ``ref`` (``controllers.safety``'s
    ``REFERENCE_CHECKS``: name -> the function as defined) replaced by a test's patch or a script's subclass (those
    run the Python reference)."""
    from controllers.flange_watch import FlangeWatch
    from controllers.ft_monitor import FTMonitor
    from controllers.held_force import HeldForceGovernor
    from controllers.tissue_bound import TissueBound
    from controllers.tool_inertia import ToolInertia

    lim, cls = sup.limits, type(sup)
    classes = {"FTMonitor": FTMonitor, "FlangeWatch": FlangeWatch, "ToolInertia": ToolInertia,
               "HeldForceGovernor": HeldForceGovernor}
    same = all((getattr(classes[name.split(".")[0]], name.split(".")[1]) if "." in name else getattr(cls, name))
               is method for name, method in ref.items())
    return (same and lim.ft_monitor and lim.flange is not None and type(sup._tool_inertia) is ToolInertia
            and type(sup._ft_monitor) is FTMonitor and type(sup._flange_watch) is FlangeWatch
            and type(lim.tissue) is TissueBound and type(sup._flange_watch.tissue) is TissueBound
            and sup._flange_watch.tissue == lim.tissue
            and (sup._held is None or type(sup._held) is HeldForceGovernor))


def force_checks(sup, state, T, J) -> tuple[str | None, float]:
    """``SafetySupervisor._force_checks`` through :func:`force_checks_tick` (one kernel call)."""
    f = sup._fast
    Tw, Jw = writable(T, J)
    flange = getattr(state, "flange_wrench", None)
    w = np.asarray(state.wrench, dtype=float)
    has_flange = flange is not None
    code = force_checks_tick(w, Jw, np.asarray(state.qd, dtype=float), Tw,
                             np.asarray(flange, dtype=float) if has_flange else w, has_flange, sup._tick, f.state,
                             f.params, f.pre, f.tw)
    return FAULTS[code], float(f.pre[2])


def decision(sup, state, T, J, qd, magnitude) -> tuple[np.ndarray | None, bool, np.ndarray]:
    """``SafetySupervisor._decide`` through :func:`decide`: (the push direction or None, the command left alone,
    the command's twist J q̇); sets the governor's bound, its pressed flag and the entry cap as the reference does."""
    f = sup._fast
    has_push = magnitude >= sup.limits.touch_force_n
    out, v = np.empty(6), np.empty(6)
    Tw, Jw = writable(T, J)
    alone = decide(f.state, f.params, Tw, Jw, qd, state.q, magnitude, has_push,
                   np.asarray(state.wrench, dtype=float), pack_v_out(sup), sup._held_pressed, sup._box_arr, sup._lo,
                   sup._hi, out, v)
    keep_decision(sup, out)
    return (out[:3] if has_push else None), alone, v


def pack_v_out(sup) -> np.ndarray:
    """The last commanded velocity ``sup._v_out`` written into :func:`decide`'s ``v_out`` array (flag, x, y, z;
    flag 0: none yet), which it returns."""
    vo, v_out = sup._v_out, sup._fast.v_out
    if vo is None:
        v_out[0] = 0.0
    else:
        v_out[0], v_out[1], v_out[2], v_out[3] = 1.0, vo[0], vo[1], vo[2]
    return v_out


def keep_decision(sup, out: np.ndarray) -> None:
    """What :func:`decide` leaves in ``out[3:]`` kept as the reference keeps it: the governor's bound where it acts,
    the pressed flag cleared, the entry cap."""
    acts, bound, cap = out[3:].tolist()
    sup._held_bound = bound if acts > 0.5 and sup._held is not None else None
    sup._held_pressed = False
    sup._entry_cap = cap


def sync_python(sup) -> None:
    """Write the compiled state back into the supervisor's Python objects (its F/T monitor, flange watch, tool
    inertia, governor and the last sample), so whoever reads them sees what the reference would hold."""
    s = sup._fast.state.tolist()
    m = sup._ft_monitor
    m._last = s[M_LAST:M_LAST + 6] if s[M_HAS_LAST] else None
    m._same_all, m._same_axis = int(s[M_SAME_ALL]), [int(x) for x in s[M_SAME_AXIS:M_SAME_AXIS + 3]]
    m._samples = [(int(s[M_S + 2 * k]), s[M_S + 2 * k + 1]) for k in range(int(s[M_NS]))]
    m._tick, m._changes, m._abs_d2 = int(s[M_TICK]), int(s[M_CHANGES]), s[M_ABS_D2]
    m._last_step, m.fresh = (s[M_STEP] if s[M_HAS_STEP] else None), bool(s[M_FRESH])
    w = sup._flange_watch
    w._offset, w._offset_n = tuple(s[F_OFF:F_OFF + 3]), int(s[F_OFFN])
    w._prev = tuple(s[F_PREV:F_PREV + 3]) if s[F_HAS_PREV] else None
    w._prev_step, w._abs_d2 = (s[F_STEP] if s[F_HAS_STEP] else None), s[F_ABS_D2]
    w._samples = [(int(s[o]), s[o + 1], np.array(s[o + 2:o + 5]), np.array(s[o + 5:o + 8]))
                  for o in range(F_S, F_S + 8 * int(s[F_NS]), 8)]
    w.excess_n = s[F_EXCESS]
    sup._tool_inertia._v = [tuple(s[k:k + 3]) for k in range(I_V, I_V + 3 * int(s[I_N]), 3)]
    if sup._held is not None:
        sup._held.integral_m_s, sup._held.engaged = s[H_INT], bool(s[H_ENG])
    sup._ft_raw = tuple(s[C_RAW:C_RAW + 3]) if s[C_HAS] else None
    sup._ft_contact = tuple(s[C_CONTACT:C_CONTACT + 3]) if s[C_HAS] else None
    sup._last_sample = ((int(s[L_TICK]), s[L_FORCE], np.array(s[L_P:L_P + 3]), np.array(s[L_V:L_V + 3]))
                        if s[L_HAS] else None)
    sup._stoppable = (s[S_MAG], s[S_SPEED])


class FastChecks:
    """A supervisor's compiled state (the parameters, the state array, the kernels' buffers) and its two calls a
    tick: :func:`force_checks` and :func:`decision`."""

    force_checks = staticmethod(force_checks)
    decision = staticmethod(decision)

    def __init__(self, sup):
        self.params, self.state = params(sup), new_state(sup)
        self.pre, self.tw = np.empty(9), np.empty(6)
        self.v_out = np.zeros(4)

"""The compiled supervisor's two float64 arrays (``controllers.fast_safety_kernels``): the checks' state and the
parameters, index by index, and the fault codes the kernels return."""

FAULTS = (None, "ft_zero", "ft_stale", "ft_saturated", "force_rate", "flange_force")

# the state array: FT monitor, tool inertia, the compensated reading, the last sample, flange watch, governor
M_HAS_LAST, M_LAST, M_SAME_ALL, M_SAME_AXIS, M_NS, M_S = 0, 1, 7, 8, 11, 12  # M_S: (tick, −Fz) × 2, oldest first
M_TICK, M_CHANGES, M_ABS_D2, M_HAS_STEP, M_STEP, M_FRESH = 16, 17, 18, 19, 20, 21
I_N, I_V = 22, 23  # the centre of mass's velocities kept (≤ 3), oldest first (3 × 3)
C_HAS, C_RAW, C_CONTACT = 32, 33, 36  # the last sample's force as read and with the tool's inertia added back
L_HAS, L_TICK, L_FORCE, L_P, L_V = 40, 41, 42, 43, 46  # the body-push test's last sample
F_OFF, F_OFFN, F_HAS_PREV, F_PREV, F_HAS_STEP, F_STEP, F_ABS_D2, F_NS, F_S = 50, 53, 54, 55, 58, 59, 60, 61, 62
F_EXCESS = 78  # F_S: (tick, |F|, p (3), v (3)) × 2, oldest first
H_INT, H_ENG, S_MAG, S_SPEED, S_CAP = 80, 81, 82, 83, 84  # governor; the stoppable-speed solve; the entry cap
STATE_SIZE = 85

# the parameter array
(P_MASS, P_R, P_DT, P_TOUCH, P_RATE_FROM, P_RATE_STOP, P_SCALE, P_KRATE, P_DAMP, P_REACT, P_FLIM,
 P_FL_SIGMAS, P_FL_MIN, P_FL_ALLOW, P_FL_FROM, P_FL_TOUCH, P_FL_HARD, P_FL_AVG, P_FL_OFFS, P_FL_LIVE,
 P_FL_NOISE, P_HAS_HELD, P_H_LIMIT, P_H_RAMP, P_H_RELEASE, P_H_APPROACH, P_H_BACKOFF, P_H_INTEGRAL,
 P_H_MAXB, P_ACCEL, P_RECOVERY, P_SOFT, P_KB, P_REACH, P_PROBE_SPEED, P_JOINT_SPEED) = (
    0, 1, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23, 24, 25, 26, 27, 28, 29, 30,
    31, 32, 33, 34, 35, 36, 37)
PARAM_SIZE = 38

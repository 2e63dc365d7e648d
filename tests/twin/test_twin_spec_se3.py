"""``twin.spec.pose_exp``/``pose_log`` with their identities as constants: bit for bit the np.eye formulas."""

import numpy as np

from twin.spec import pose_exp, pose_log


def _hat(w):
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def _exp_reference(a):
    v, w = a[:3], a[3:]
    theta2 = float(w @ w)
    W = _hat(w)
    W2 = W @ W
    if theta2 < 1e-6:
        A = 1.0 - theta2 / 6.0 + theta2 * theta2 / 120.0
        B = 0.5 - theta2 / 24.0 + theta2 * theta2 / 720.0
        C = 1.0 / 6.0 - theta2 / 120.0 + theta2 * theta2 / 5040.0
    else:
        theta = np.sqrt(theta2)
        A, B, C = np.sin(theta) / theta, (1.0 - np.cos(theta)) / theta2, (theta - np.sin(theta)) / (theta2 * theta)
    T = np.eye(4)
    T[:3, :3] = np.eye(3) + A * W + B * W2
    T[:3, 3] = (np.eye(3) + B * W + C * W2) @ v
    return T


def test_pose_exp_is_the_np_eye_formula_bit_for_bit_and_log_inverts_it():
    rng = np.random.default_rng(2)
    for k in range(3000):
        a = rng.normal(0.0, 1.0, 6) * np.array([0.002] * 3 + [[1e-7, 1e-3, 0.05, 1.0, 3.1][k % 5]] * 3)
        T = pose_exp(a)
        assert T.tobytes() == _exp_reference(a).tobytes()
        if np.linalg.norm(a[3:]) < 3.0:  # the log's angle is in [0, π]
            assert np.allclose(pose_log(T), a, atol=1e-9)

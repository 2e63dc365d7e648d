"""Every standard plane of every training subject and of held-out subjects is reachable by the arm."""

import numpy as np
import pytest

from twin.anatomy import make_subject
from twin.views import standard_plane
from twin.views.planes import pose_at_force
from twin.kinematics import HOME_Q

world_module = pytest.importorskip("twin.world")

SUBJECTS = list(range(10)) + [10, 11, 57]


def test_all_standard_planes_are_reachable_at_the_nominal_lying_position():
    world = world_module.ScannerWorld()
    failures = []
    try:
        for sid in SUBJECTS:
            subject = make_subject(sid)
            world.reset(seed=0, subject=subject, lying_position="nominal")
            for task in range(1, 6):
                T = pose_at_force(subject, standard_plane(subject, task).T_torso_probe, 5.0)  # as place_probe
                result = world.ik_torso(T, q0=HOME_Q)
                if not (result.success and world.kin.within_limits(result.q)):
                    failures.append((sid, task, round(result.pos_err * 1e3, 1)))
    finally:
        world.close()
    assert failures == [], f"(subject, task, IK position error mm) unreachable: {failures}"
    assert np.isfinite(HOME_Q).all()

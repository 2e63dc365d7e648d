"""Patient anatomy in the torso frame: seeded subjects, analytic organs, the five standard planes.

Usage::

    from twin.anatomy import make_subject, standard_plane, plane_error
    subject = make_subject(3)                      # training pool 0-9, held-out >= 10
    plane = standard_plane(subject, task_id=4)     # left kidney long axis
    plane.T_torso_probe                            # 4x4 target probe_tip pose (torso frame)
"""

from twin.anatomy.labels import LABEL_NAMES, LABELS, ORGAN_LABELS
from twin.anatomy.organs import Anatomy, Capsule, Ellipsoid
from twin.anatomy.subjects import N_TRAINING_SUBJECTS, POOL_BODY_TYPES, Subject, make_subject, mean_subject

__all__ = ["LABELS", "LABEL_NAMES", "ORGAN_LABELS", "Anatomy", "Capsule", "Ellipsoid", "Subject", "make_subject",
           "mean_subject", "N_TRAINING_SUBJECTS", "POOL_BODY_TYPES", "standard_plane", "plane_error",
           "atlas_plane", "StandardPlane"]


def __getattr__(name):  # planes import lazily (they use the ultrasound simulator to pick acoustic windows)
    if name in ("standard_plane", "plane_error", "atlas_plane", "StandardPlane"):
        from twin.anatomy import planes

        return getattr(planes, name)
    raise AttributeError(f"module 'twin.anatomy' has no attribute {name!r}")

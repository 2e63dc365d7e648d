"""Patient anatomy in the torso frame: seeded subjects, analytic organs, tissue labels.

The five standard planes, chosen from each subject's anatomy by the acoustic window, are ``twin.views``.

Usage::

    from twin.anatomy import make_subject
    subject = make_subject(3)                      # training pool 0-9, held-out >= 10
    subject.anatomy.landmarks["left_kidney_axis"]  # the kidney's bipolar axis (torso frame)
"""

from twin.anatomy.labels import LABEL_NAMES, LABELS, ORGAN_LABELS
from twin.anatomy.organs import Anatomy, Capsule, Ellipsoid
from twin.anatomy.subjects import N_TRAINING_SUBJECTS, POOL_BODY_TYPES, Subject, make_subject, mean_subject

__all__ = ["LABELS", "LABEL_NAMES", "ORGAN_LABELS", "Anatomy", "Capsule", "Ellipsoid", "Subject", "make_subject",
           "mean_subject", "N_TRAINING_SUBJECTS", "POOL_BODY_TYPES"]

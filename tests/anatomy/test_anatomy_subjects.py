"""Subjects: determinism, the training pool's body-type mix, held-out ids, anatomy landmarks, breathing."""

import numpy as np
import pytest

from twin.anatomy import LABELS, make_subject, mean_subject
from twin.anatomy.subjects import POOL_BODY_TYPES
from twin.body import TorsoShape
from twin.breathing import Breathing


def test_pool_mixes_body_types_like_the_paper():
    types = [make_subject(i).body_type for i in range(10)]
    assert types == list(POOL_BODY_TYPES)
    assert (types.count("slim"), types.count("normal"), types.count("obese")) == (3, 4, 3)


def test_subjects_are_deterministic_and_distinct():
    a, b = make_subject.__wrapped__(4), make_subject.__wrapped__(4)  # bypass the cache: rebuilt from the id
    assert a.shape == b.shape and a.fat_thickness_m == b.fat_thickness_m
    assert np.allclose(a.anatomy.landmarks["left_kidney_centre"], b.anatomy.landmarks["left_kidney_centre"])
    c = make_subject(7)  # also slim, another person
    assert a.body_type == c.body_type == "slim"
    assert abs(a.shape.half_width_m - c.shape.half_width_m) > 1e-4
    assert np.linalg.norm(a.anatomy.landmarks["left_kidney_centre"] - c.anatomy.landmarks["left_kidney_centre"]) > 1e-3


def test_held_out_ids_are_new_subjects_with_valid_body_types():
    held = [make_subject(i) for i in (10, 11, 57, 1234)]
    assert all(s.held_out and s.body_type in ("slim", "normal", "obese") for s in held)
    assert not make_subject(3).held_out
    assert make_subject(12, "obese").body_type == "obese"
    with pytest.raises(ValueError, match="valid: slim, normal, obese"):
        make_subject(1, "athletic")
    with pytest.raises(ValueError, match=">= 0"):
        make_subject(-3)


def test_body_types_differ_in_fat_shape_and_stiffness():
    slim, obese = mean_subject("slim"), mean_subject("obese")
    assert slim.fat_thickness_m == pytest.approx(0.010) and obese.fat_thickness_m == pytest.approx(0.040)
    assert obese.shape.sagittal_diameter_m - slim.shape.sagittal_diameter_m > 0.08
    assert obese.wall_modulus_pa < slim.wall_modulus_pa
    assert obese.tissue.indentation_for(5.0) > 1.5 * slim.tissue.indentation_for(5.0)


def test_skin_is_the_torso_shape_the_physics_uses():
    s = make_subject(2)
    assert isinstance(s.shape, TorsoShape)
    # wall layers are measured below that very skin: a point 1 mm under it is skin, 10 mm under it is fat
    p, n = s.shape.surface_point(0.05, 0.3)
    labels = s.anatomy.labels_at(np.stack([p - 0.001 * n, p - 0.010 * n, p + 0.002 * n]))
    assert labels.tolist() == [LABELS["skin"], LABELS["fat"], LABELS["none"]]


@pytest.mark.parametrize("subject_id", [0, 1, 2, 57])
def test_landmarks_lie_in_their_organs(subject_id):
    s = make_subject(subject_id)
    m = s.anatomy.landmarks
    pts = np.stack([m["left_kidney_centre"], m["aorta_target"], m["liver_dome"], m["left_lobe"]])
    got = s.anatomy.labels_at(pts).tolist()
    assert got[0] in (LABELS["left_kidney"], LABELS["left_renal_sinus"])
    assert got[1] == LABELS["aorta"]
    assert got[2] == LABELS["liver"] and got[3] == LABELS["liver"]
    # the hilum opens medially: just outside it, towards the midline, is the renal sinus or its vessels
    inner = m["left_hilum"] + 0.004 * m["left_kidney_lateral"]
    assert s.anatomy.labels_at(inner[None])[0] in (LABELS["left_renal_sinus"], LABELS["renal_vessel"])
    # the costal margin descends laterally from the xiphisternum to the 10th cartilage
    assert s.anatomy.costal_margin_x(0.1) - s.anatomy.costal_margin_x(1.1) > 0.10


def test_breathing_moves_liver_and_kidney_caudally_by_their_excursions():
    s = make_subject(1)
    b = Breathing("normal")
    t_peak = 0.5 / b.rate_hz  # end-inspiration
    for name, excursion in (("liver_dome", 0.0124), ("left_kidney_centre", 0.0075)):
        d = s.anatomy.landmark(name, b, t_peak) - s.anatomy.landmark(name, b, 0.0)
        assert d[0] == pytest.approx(-excursion, abs=1e-9) and abs(d[1]) + abs(d[2]) < 1e-12
    # the aorta does not move
    assert np.allclose(s.anatomy.landmark("aorta_target", b, t_peak), s.anatomy.landmark("aorta_target", b, 0.0))

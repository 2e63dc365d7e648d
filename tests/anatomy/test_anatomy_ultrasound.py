"""B-mode synthesis: contact, force, visibility, determinism, speckle, image geometry, breathing."""

import math

import numpy as np
import pytest

from twin.anatomy import LABELS, make_subject
from twin.views import standard_plane
from twin.views.planes import contact_onset, frame_from, pose_at_force
from twin.breathing import AMPLITUDES_M, Breathing
from twin.probe import DEFAULT_PROBE
from twin.ultrasound import UltrasoundSimulator, scan_convert
from twin.views import plane_quality

NORMAL = 1  # a normal-body subject of the training pool
FIRST_5_CM = int(round(0.05 / DEFAULT_PROBE.depth_m * 128))


@pytest.fixture(scope="module")
def normal_sim():
    return UltrasoundSimulator(make_subject(NORMAL), breathing=Breathing("none"))


def test_black_image_without_contact(normal_sim):
    s = normal_sim.subject
    for task in (1, 4):
        T = standard_plane(s, task).T_torso_probe.copy()
        T[:3, 3] -= 0.005 * T[:3, 2]  # lifted 5 mm
        frame = normal_sim.render(T, 0.0)
        assert frame.bmode.dtype == np.uint8 and frame.bmode.shape == (128, 128)
        assert frame.coupled_frac == 0.0 and int(frame.bmode.max()) == 0 and int(frame.labels.max()) == 0
        # even when a (wrong) force is reported, a face 5 mm off the skin does not image
        assert int(normal_sim.render(T, 5.0).bmode.max()) == 0


def test_near_field_brightness_rises_with_force_then_saturates(normal_sim):
    s = normal_sim.subject
    T0 = standard_plane(s, 1).T_torso_probe
    mean = {f: float(normal_sim.render(pose_at_force(s, T0, f), f).bmode[:FIRST_5_CM].mean())
            for f in (1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 9.0, 12.0)}
    rising = [mean[f] for f in (1.0, 2.0, 3.0, 4.0, 5.0, 6.0)]
    assert all(b > a for a, b in zip(rising[:-1], rising[1:]))
    assert mean[6.0] > 1.5 * mean[1.0]
    assert mean[12.0] - mean[6.0] < 0.25 * (mean[6.0] - mean[1.0])
    assert abs(mean[12.0] - mean[9.0]) < 0.03 * mean[9.0]  # saturated


@pytest.mark.parametrize("subject_id", [0, 1, 2, 12])  # slim, normal, obese, held out
def test_target_visible_at_its_standard_plane_and_not_5_cm_away(subject_id):
    s = make_subject(subject_id)
    sim = UltrasoundSimulator(s, breathing=Breathing("none"))
    for task in range(1, 6):
        plane = standard_plane(s, task)
        T = pose_at_force(s, plane.T_torso_probe, 5.0)
        q = plane_quality(sim.render(T, 5.0).labels, s, task, T)
        assert q.ok and q.visible_frac >= 0.6, (task, q)
        away = plane.T_torso_probe.copy()
        away[:3, 3] = contact_onset(s.shape, away[:3, :3], away[:3, 3] + 0.05 * away[:3, 1])
        away = pose_at_force(s, away, 5.0)
        q_away = plane_quality(sim.render(away, 5.0).labels, s, task, away)
        assert not q_away.ok and q_away.visible_frac < 0.2, (task, q_away)


def test_same_pose_gives_the_identical_image(normal_sim):
    s = normal_sim.subject
    T = pose_at_force(s, standard_plane(s, 2).T_torso_probe, 5.0)
    a = normal_sim.render(T, 5.0, t_s=0.7)
    b = normal_sim.render(T, 5.0, t_s=0.7)
    c = UltrasoundSimulator(s, breathing=Breathing("none")).render(T, 5.0, t_s=0.7)
    assert np.array_equal(a.bmode, b.bmode) and np.array_equal(a.bmode, c.bmode)
    assert np.array_equal(a.labels, c.labels)
    assert a.bmode.std() > 10.0  # a textured image, not a flat one


def _corr(a, b):
    a, b = a.astype(float).ravel(), b.astype(float).ravel()
    return float(np.corrcoef(a, b)[0, 1])


def test_the_image_is_formed_when_first_read_and_is_the_same_whenever_it_is(normal_sim):
    """``render`` forms the labels at once and the B-mode image at its first read: read at once, after other
    frames were rendered, or after a pickle round trip, it is the same image."""
    import pickle

    s = normal_sim.subject
    T = pose_at_force(s, standard_plane(s, 2).T_torso_probe, 5.0)
    at_once = normal_sim.render(T, 5.0, t_s=0.4)
    image = at_once.bmode.copy()
    late = normal_sim.render(T, 5.0, t_s=0.4)
    assert not late.formed and late.labels.max() > 0
    for task in (1, 3, 4):  # other frames in between
        normal_sim.render(pose_at_force(s, standard_plane(s, task).T_torso_probe, 5.0), 5.0).bmode
    np.testing.assert_array_equal(late.labels, at_once.labels)
    np.testing.assert_array_equal(late.bmode, image)
    assert late.formed and late.bmode is late.bmode  # formed once, then kept
    shipped = pickle.loads(pickle.dumps(normal_sim.render(T, 5.0, t_s=0.4)))
    assert shipped.formed
    np.testing.assert_array_equal(shipped.bmode, image)
    np.testing.assert_array_equal(shipped.anatomy, at_once.anatomy)
    assert shipped.coupled_frac == at_once.coupled_frac and shipped.t_s == at_once.t_s


def test_speckle_moves_with_the_anatomy(normal_sim):
    """Rotating the probe about its arc centre by k scan-line angles shifts the deep image by k columns."""
    s = normal_sim.subject
    T = pose_at_force(s, standard_plane(s, 2).T_torso_probe, 5.0)
    k = 4
    step = k * DEFAULT_PROBE.sector_rad / 128
    c, sn = math.cos(step), math.sin(step)
    Ry = np.array([[c, 0, sn], [0, 1, 0], [-sn, 0, c]])
    centre = np.array([0.0, 0.0, -DEFAULT_PROBE.radius_m])
    T2 = T.copy()
    T2[:3, :3] = T[:3, :3] @ Ry
    T2[:3, 3] = T[:3, 3] + T[:3, :3] @ (centre - Ry @ centre)
    a = normal_sim.render(T, 5.0).bmode[64:, 24:104].astype(float)  # deep rows: no compression change
    b = normal_sim.render(T2, 5.0).bmode[64:, 24:104].astype(float)
    same_tissue = _corr(b[:, :-k], a[:, k:])  # new column j images the tissue of old column j + k
    same_pixels = _corr(b, a)
    assert same_tissue > 0.9 and same_tissue > same_pixels + 0.3


@pytest.mark.parametrize("row,col", [(64, 80), (100, 40), (45, 30)])
def test_point_scatterer_lands_on_its_pixel(normal_sim, row, col):
    """The documented geometry: depth s_i = (i + ½)·depth/H, angle θ_j = −sector/2 + (j + ½)·sector/W."""
    s = normal_sim.subject
    T = pose_at_force(s, standard_plane(s, 1).T_torso_probe, 3.0)
    p = DEFAULT_PROBE
    depth = (row + 0.5) * p.depth_m / 128
    theta = -p.half_sector + (col + 0.5) * p.sector_rad / 128
    local = np.array([(p.radius_m + depth) * math.sin(theta), 0.0, (p.radius_m + depth) * math.cos(theta) - p.radius_m])
    point = T[:3, :3] @ local + T[:3, 3]

    def linear(frame):  # undo the log compression (the echo intensity, up to a constant)
        return 10.0 ** (frame.bmode.astype(float) * normal_sim.dynamic_range_db / 255.0 / 10.0)

    base = linear(normal_sim.render(T, 3.0))
    lit_frame = normal_sim.render(T, 3.0, scatterers=np.array([[*point, 300.0]]))
    assert np.all(lit_frame.coupling[col - 3:col + 4] == 1.0)  # inside the contact patch (no edge roll-off)
    diff = linear(lit_frame) - base
    assert int(lit_frame.bmode.max()) < 255 or lit_frame.bmode[row, col] < 255  # not saturated
    assert np.unravel_index(int(np.argmax(diff)), diff.shape) == (row, col)
    assert lit_frame.bmode[row, col] > normal_sim.render(T, 3.0).bmode[row, col] + 30
    # out of the elevation slab (1 cm beside the plane) it is not imaged
    off = normal_sim.render(T, 3.0, scatterers=np.array([[*(point + 0.01 * T[:3, 1]), 300.0]]))
    assert np.array_equal(off.bmode, normal_sim.render(T, 3.0).bmode)
    rows, cols = normal_sim.geometry.pixel(local[None])
    assert (int(rows[0]), int(cols[0])) == (row, col)


def test_breathing_moves_the_liver_in_the_image_by_the_expected_amount():
    s = make_subject(NORMAL)
    breathing = Breathing("normal")
    sim = UltrasoundSimulator(s, breathing=breathing)
    # sagittal plane over the left lobe, probe x caudal: inspiration moves the liver towards +x in the fan
    y0 = float(s.anatomy.landmarks["left_lobe"][1]) + 0.01
    R = frame_from((0.0, 0.0, -1.0), (-1.0, 0.0, 0.0))
    p, _ = s.shape.surface_point(0.11, math.asin(y0 / s.shape.half_width_m))
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, contact_onset(s.shape, R, p)
    T = pose_at_force(s, T, 5.0)
    width = 512
    masks = [scan_convert(sim.render(T, 5.0, t_s=t).anatomy == LABELS["liver"], sim.geometry, width, nearest=True)
             for t in (0.0, 0.5 / breathing.rate_hz)]  # end-expiration, end-inspiration
    x_min, x_max, _, _ = sim.geometry.fan_extent()
    px_m = (x_max - x_min) / width
    best, best_iou = None, -1.0
    for dz in range(-6, 7):
        for dx in range(-40, 41):
            shifted = np.roll(np.roll(masks[0], dx, axis=1), dz, axis=0)
            iou = np.count_nonzero(shifted & masks[1]) / max(1, np.count_nonzero(shifted | masks[1]))
            if iou > best_iou:
                best, best_iou = (dx, dz), iou
    assert masks[0].sum() > 5000 and best_iou > 0.85
    assert best[0] * px_m == pytest.approx(AMPLITUDES_M["normal"]["liver"], abs=1.5 * px_m)
    assert abs(best[1]) <= 1  # cranio-caudal motion only


def test_image_size_is_configurable():
    s = make_subject(2)
    sim = UltrasoundSimulator(s, size=(96, 64))
    f = sim.render(pose_at_force(s, standard_plane(s, 4).T_torso_probe, 5.0), 5.0)
    assert f.bmode.shape == (96, 64) and f.labels.shape == (96, 64) and f.coupling.shape == (64,)
    assert (f.labels == LABELS["left_kidney"]).sum() > 100


def test_the_breath_offset_is_the_largest_offset_over_a_breath_and_the_centre_halves_it():
    from twin.views.breath import breath_centre_shift, breath_offset
    from twin.views.planes import plane_error, standard_plane
    from twin.anatomy.subjects import make_subject
    from twin.breathing import Breathing

    s, breathing = make_subject(101), Breathing("normal", 0.29, 0.4)
    T = standard_plane(s, 5).T_torso_probe
    sampled = max(plane_error(s, 5, T, t, breathing)[1] for t in np.linspace(0.0, 1 / 0.29, 400))
    assert breath_offset(s, 5, T, breathing) == pytest.approx(sampled, abs=2e-5)
    assert breath_offset(s, 5, T, breathing) > 0.005  # the kidney's 7.5 mm excursion, mostly across the plane
    centred = T.copy()
    centred[:3, 3] += breath_centre_shift(s, 5, breathing)
    assert breath_offset(s, 5, centred, breathing) == pytest.approx(0.5 * breath_offset(s, 5, T, breathing), rel=0.02)
    assert breath_offset(s, 5, T, Breathing("none")) == pytest.approx(plane_error(s, 5, T)[1], abs=1e-12)

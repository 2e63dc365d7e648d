"""The recording's geometry without rerun: URDF visuals, the B-mode fan in the imaging plane, the fan conversion,
SAMM's alpha; and the import rules (rerun only when used, never in twin/ or controllers/)."""

import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from scenarios.recording import scene
from scenarios.recording.stream import samm_alpha
from twin.kinematics import URDF_PATH, RobotKinematics
from twin.probe import DEFAULT_PROBE
from twin.ultrasound.geometry import ImageGeometry, scan_convert

ROOT = Path(__file__).resolve().parents[3]


def test_every_urdf_visual_is_read_with_its_link_and_a_rotation():
    visuals = scene.urdf_visuals(URDF_PATH)
    assert len(visuals) == len(ET.parse(URDF_PATH).getroot().findall("link/visual"))
    assert {v.kind for v in visuals} == {"cylinder", "box", "mesh"}
    for v in visuals:
        R = v.T_link_visual[:3, :3]
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-9) and v.link in scene.link_names(URDF_PATH)
    mesh = next(v for v in visuals if v.kind == "mesh")
    verts, tris = scene.read_obj(mesh.mesh_path)
    faces = [line for line in mesh.mesh_path.read_text().splitlines() if line.startswith("f ")]
    assert len(tris) == len(faces) > 0 and tris.max() < len(verts) and verts.shape[1] == 3  # the probe head


def test_rpy_follows_the_urdf_convention():
    R = scene.rpy_matrix([0.0, np.pi / 2, 0.0])  # pitch +90 deg turns x onto -z
    assert np.allclose(R @ [1, 0, 0], [0, 0, -1], atol=1e-12)
    R = scene.rpy_matrix([0.3, -0.2, 1.1])
    Rz = scene.rpy_matrix([0, 0, 1.1])
    Ry = scene.rpy_matrix([0, -0.2, 0])
    Rx = scene.rpy_matrix([0.3, 0, 0])
    assert np.allclose(R, Rz @ Ry @ Rx)


def test_link_poses_put_the_probe_tip_where_the_kinematics_does():
    kin, q = RobotKinematics(), np.array([0.1, -1.7, 1.8, -1.6, -1.5, 0.2])
    poses = scene.link_poses(kin, q, scene.link_names(URDF_PATH))
    assert np.allclose(poses["probe_tip"], kin.forward(q, "probe_tip")) and np.allclose(poses["base_link"], np.eye(4))


def test_the_fan_mesh_lies_in_the_imaging_plane_and_maps_the_scan_line_image():
    geo = ImageGeometry(DEFAULT_PROBE, (128, 96))
    verts, tris, uv = scene.fan_mesh(geo)
    assert np.allclose(verts[:, 1], 0.0)  # the x-z plane of probe_tip
    assert tris.max() < len(verts) and uv.min() >= 0.0 and uv.max() <= 1.0
    nr, nc = scene.FAN_GRID
    assert np.allclose(verts[0], geo.point(-0.5, -0.5)) and np.allclose(uv[0], [0.0, 0.0])
    assert np.allclose(verts[-1], geo.point(127.5, 95.5)) and np.allclose(uv[-1], [1.0, 1.0])
    depth = np.linalg.norm(verts[-nc] - [0, 0, -DEFAULT_PROBE.radius_m]) - DEFAULT_PROBE.radius_m
    assert depth == pytest.approx(DEFAULT_PROBE.depth_m, rel=1e-6)  # the far arc at the image's depth
    img = np.random.default_rng(0).integers(0, 256, (128, 96), dtype=np.uint8)
    assert np.array_equal(scene.FanConverter(geo)(img), scan_convert(img, geo, width_px=256))
    tex = scene.bmode_texture(img)
    assert tex.shape == (scene.FAN_TEXTURE_PX, scene.FAN_TEXTURE_PX, 3) and tex[0, 0, 0] == img[0, 0]


def test_z_to_turns_z_onto_the_capsule_axis():
    from scipy.spatial.transform import Rotation

    for d in ([1, 2, 3], [0, 0, -1], [0, 0, 1], [-1, 0, 0]):
        R = Rotation.from_quat(scene.z_to(np.array(d, float))).as_matrix()
        assert np.allclose(R @ [0, 0, 1], np.array(d) / np.linalg.norm(d), atol=1e-12)


def test_organs_are_batched_by_motion_group_with_their_labels_and_skip_the_wall_layers():
    from twin.anatomy import LABELS, make_subject

    subject = make_subject(3)
    batches = {b.group: b for b in scene.organ_batches(subject)}
    assert set(batches) == {"static", "liver", "kidney"}
    assert LABELS["liver"] in batches["liver"].ellipsoids[3] and LABELS["aorta"] in batches["static"].capsules[4]
    shown = sum((0 if b.ellipsoids is None else len(b.ellipsoids[0])) +
                (0 if b.capsules is None else len(b.capsules[0])) for b in batches.values())
    assert shown == sum(p.label not in scene.HIDDEN_LABELS for p in subject.organs) > 100
    classes = {i for i, _, _ in scene.organ_classes()}
    assert not classes & scene.HIDDEN_LABELS and LABELS["left_kidney"] in classes


def test_samm_alpha_is_the_checkpoints_sigmoid_and_none_without_samm():
    class Samm:
        tau, gamma, alpha_low, alpha_high = 5.0, 2.0, 0.1, 1.0

    class Model:
        samm = Samm()

    class Vla:
        model = Model()

    class Wrapped:  # the wrappers hold the policy as ``inner``
        inner = Vla()

    alpha = samm_alpha(Wrapped())
    assert alpha(np.array([3.0, 4.0, 0.0, 9, 9, 9])) == pytest.approx(0.55)  # |f| = tau: half way
    assert alpha(np.zeros(6)) == pytest.approx(0.1 + 0.9 / (1 + np.exp(2.5)))
    assert samm_alpha(object()) is None


def test_rerun_is_imported_only_when_used_and_never_by_twin_or_controllers():
    code = ("import sys, scenarios, scenarios.recording, scenarios.recording.recorder, scenarios.commands.view; "
            "assert 'rerun' not in sys.modules and 'torch' not in sys.modules, sorted(sys.modules)")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)
    for package in ("twin", "controllers"):
        for path in (ROOT / package).rglob("*.py"):
            text = path.read_text()
            assert "import rerun" not in text and "from rerun" not in text, path

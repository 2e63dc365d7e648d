"""The learned perception of the realistic scanners: Dice, classes, the registration error model, the
segmentation's determinism, the frames it is trained on."""

import math

import numpy as np
import pytest

from controllers.perception import classes as C
from controllers.perception.registration import error_at, estimated_registration, registration_error
from twin.anatomy.labels import LABELS


def test_dice_on_a_toy_case():
    truth = np.array([[0, 1, 1, 0], [2, 2, 0, 0]])
    pred = np.array([[0, 1, 0, 0], [2, 2, 2, 3]])
    d = C.dice(pred, truth, n_classes=5)
    # class 0: truth {0,3,6,7}, pred {0,2,3}: |∩| = 2 → 4/7; class 1: 2·1/(1+2); class 2: 2·2/(3+2)
    assert d[0] == pytest.approx(4 / 7) and d[1] == pytest.approx(2 / 3) and d[2] == pytest.approx(0.8)
    assert d[3] == 0.0 and math.isnan(d[4])  # predicted only; in neither
    np.testing.assert_array_equal(C.dice_counts(pred, truth, 5)[2], [2, 3, 2])
    assert C.dice(truth, truth, 5)[:3].tolist() == [1.0, 1.0, 1.0]


def test_dice_rejects_images_of_different_size():
    with pytest.raises(ValueError, match="differ in size"):
        C.dice(np.zeros((2, 2), int), np.zeros((2, 3), int))


def test_label_image_maps_to_the_task_structures():
    labels = np.array([LABELS["aorta"], LABELS["liver"], LABELS["left_renal_sinus"], LABELS["left_kidney"],
                       LABELS["renal_vessel"], LABELS["right_kidney"], LABELS["rib"], 0], np.uint8)
    assert C.to_classes(labels).tolist() == [1, 2, 3, 3, 4, 0, 0, 0]
    from twin.views.planes import target_labels

    assert [C.task_classes(target_labels(t)) for t in (1, 2, 3, 4, 5)] == [(1,), (2,), (2,), (3,), (3, 4)]
    with pytest.raises(ValueError, match="no segmented class"):
        C.task_classes([LABELS["spleen"]])


def test_registration_error_is_seeded_and_reproducible():
    site = np.array([0.3, 0.05, 0.2])
    a, b = registration_error(7, site), registration_error(7, site)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, registration_error(8, site))
    T = np.eye(4)
    T[:3, 3] = (0.5, -0.2, 0.8)
    np.testing.assert_array_equal(estimated_registration(T, 7, site), T @ a)
    np.testing.assert_array_equal(registration_error(7, site, 0.0, 0.0), np.eye(4))
    R = a[:3, :3]
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)


def test_registration_error_has_the_documented_spread_at_the_scan_site():
    site = np.array([0.3, 0.05, 0.2])
    errs = np.array([error_at(registration_error(s, site), site) for s in range(3000)])
    # |t| of a 3-D normal with 2 mm per axis: RMS √3·2 mm; rotation angle RMS √3·1°
    assert math.sqrt(np.mean(errs[:, 0] ** 2)) == pytest.approx(math.sqrt(3) * 0.002, rel=0.05)
    assert math.sqrt(np.mean(errs[:, 1] ** 2)) == pytest.approx(math.sqrt(3) * math.radians(1.0), rel=0.05)
    with pytest.raises(ValueError, match=">= 0"):
        registration_error(0, site, -0.001)


def test_training_frames_are_deterministic_and_labelled():
    from controllers.perception.dataset import render_frames

    b1, c1 = render_frames(3, 4, 3, seed=5)
    b2, c2 = render_frames(3, 4, 3, seed=5)
    np.testing.assert_array_equal(b1, b2)
    np.testing.assert_array_equal(c1, c2)
    assert b1.dtype == np.uint8 and c1.max() < C.N_CLASSES and (c1 == 3).any()  # the kidney is in view


@pytest.fixture(scope="module")
def segmenter():
    pytest.importorskip("torch")  # the learned perception needs the vla extra (torch, safetensors)
    from controllers.perception.segmenter import Segmenter

    return Segmenter()


def test_segmentation_forward_is_deterministic(segmenter):
    from controllers.perception.dataset import render_frames

    bmode, truth = render_frames(14, 1, 4, seed=3)
    first = np.stack([segmenter.segment(b) for b in bmode])
    second = np.stack([segmenter.segment(b) for b in bmode[::-1]])[::-1]  # another order, another call
    np.testing.assert_array_equal(first, second)
    assert first.dtype == np.uint8 and first.shape == truth.shape
    with pytest.raises(ValueError, match="trained on"):
        segmenter.segment(np.zeros((64, 64), np.uint8))


def test_segmentation_runs_on_one_thread_and_restores_the_callers(segmenter):
    """The forward runs on ``THREADS`` intra-op threads whatever the caller set (one per core cost 6-10x the CPU
    on the shared machine), gives the class image of a one-thread call, and leaves the caller's setting."""
    import torch

    from controllers.perception import segmenter as S
    from controllers.perception.dataset import render_frames

    bmode, _ = render_frames(14, 5, 3, seed=4)
    before = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        one = np.stack([segmenter.segment(b) for b in bmode])
        torch.set_num_threads(2)
        seen = []
        forward = segmenter.model.forward
        segmenter.model.forward = lambda x: (seen.append(torch.get_num_threads()), forward(x))[1]
        try:
            two = np.stack([segmenter.segment(b) for b in bmode])
        finally:
            del segmenter.model.forward
        assert seen == [S.THREADS] * len(bmode) and torch.get_num_threads() == 2
        np.testing.assert_array_equal(one, two)
    finally:
        torch.set_num_threads(before)


def test_shipped_segmentation_finds_the_structures_of_a_validation_subject(segmenter):
    """On frames it was not trained on (validation subject 15), the shipped weights segment every structure."""
    from controllers.perception.dataset import render_frames

    bmode, truth = [], []
    for task in (1, 2, 5):
        b, c = render_frames(15, task, 6, seed=11)
        bmode.append(b)
        truth.append(c)
    pred = np.stack([segmenter.segment(b) for b in np.concatenate(bmode)])
    d = C.dice(pred, np.concatenate(truth))
    assert d[1] > 0.5 and d[2] > 0.7 and d[3] > 0.7, d  # aorta, liver, kidney


def test_missing_checkpoint_is_a_clear_error(tmp_path):
    pytest.importorskip("torch")
    from controllers.perception.segmenter import SegmentationLoadError, Segmenter

    with pytest.raises(SegmentationLoadError, match="no segmentation checkpoint"):
        Segmenter(tmp_path)


def test_unknown_atlas_plane_is_a_clear_error():
    from controllers.perception.segmenter import atlas_for

    with pytest.raises(ValueError, match="none of the atlas planes"):
        atlas_for(1, np.eye(4))


def test_training_is_seeded_and_resumes(tmp_path, monkeypatch, capsys):
    """Two runs with the same arguments give the same weights; a rerun finds the finished state and resumes."""
    import json

    pytest.importorskip("torch")

    from safetensors.numpy import load_file

    from controllers.perception import train
    from controllers.perception.train import CONFIG_FILE, WEIGHTS_FILE, main

    monkeypatch.setattr(train, "TRAIN_SUBJECTS", (0,))  # one subject each: the command's logic, not its data
    monkeypatch.setattr(train, "VAL_SUBJECTS", (10,))

    def run(name):
        args = ["--work", str(tmp_path / name / "work"), "--out", str(tmp_path / name / "out"), "--train-per-task", "2",
                "--val-per-task", "1", "--epochs", "1", "--batch", "5"]
        assert main(args) == 0
        return load_file(str(tmp_path / name / "out" / WEIGHTS_FILE))

    a, b = run("a"), run("b")
    assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)
    config = json.loads((tmp_path / "a" / "out" / CONFIG_FILE).read_text())
    assert config["train_frames"] == 10 and config["val_frames"] == 5 and len(config["history"]) == 1
    assert config["train_subjects"] == [0] and set(config["val_dice"]) == set(C.CLASSES)
    capsys.readouterr()
    again = run("a")  # the state after epoch 1 is there: nothing is trained again
    log = capsys.readouterr().err
    assert "resuming after epoch 1" in log and "epoch 1/1" not in log, log
    assert all(np.array_equal(a[k], again[k]) for k in a)

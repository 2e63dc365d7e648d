"""Run-time perception of the realistic scanners: the learned segmentation and the plane quality from it alone.

``Segmenter`` runs the shipped tiny U-Net (``checkpoints/segmentation``) on one B-mode frame. ``ImageQuality``
turns its output into the scanner's ``visible_frac`` the way the oracle does (``twin.views.quality``), but
with what a real system has instead of the truth:

* the target's pixels are the *segmented* pixels of the task's structure (not the simulator's label image);
* they count only within the task's ROI around the **atlas** target landmark (the population-mean subject's),
  located through the **estimated** registration — not around the subject's own landmark;
* the share is of the atlas subject's expected section (``expected_section_px`` of the population-mean subject
  of the body type), not the subject's own.

Nothing here reads a label image, the subject's standard plane or a truth-derived quality. The atlas is found
from the atlas plane the scanner is given (one of the population-mean subjects' planes).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from controllers.perception.classes import CLASSES, task_classes
from twin.anatomy.subjects import mean_subject
from twin.errors import ForceuError
from twin.probe import DEFAULT_PROBE
from twin.spec import BODY_TYPES
from twin.ultrasound.geometry import ImageGeometry
from twin.views import atlas_planes
from twin.views.planes import target_labels, target_section_mask
from twin.views.quality import expected_section_px

DEFAULT_CHECKPOINT = Path(__file__).resolve().parents[2] / "checkpoints" / "segmentation"
# intra-op threads of one forward: torch's default (one per core) made a 128 x 128 frame cost 90-150 ms of CPU on
# the shared 2-core machine against 13-15 ms on one thread (the threads spin against each other and every other
# job); one thread also makes the class image independent of the machine's core count (docs/control.md)
THREADS = 1


class SegmentationLoadError(ForceuError, RuntimeError):
    """The segmentation checkpoint is missing or does not fit the network; the message names the problem."""


class Segmenter:
    """The tiny U-Net of a checkpoint folder (``segmentation.safetensors`` + ``config.json``), on the CPU.

    Args:
        checkpoint: the folder (default: the shipped ``checkpoints/segmentation``).
    """

    def __init__(self, checkpoint: str | Path | None = None):
        from controllers.perception.train import CONFIG_FILE, WEIGHTS_FILE

        root = Path(checkpoint) if checkpoint is not None else DEFAULT_CHECKPOINT
        if not (root / WEIGHTS_FILE).is_file() or not (root / CONFIG_FILE).is_file():
            raise SegmentationLoadError(f"no segmentation checkpoint in {root} (needs {WEIGHTS_FILE} and "
                                        f"{CONFIG_FILE}; train one with python -m controllers.perception.train)")
        self.config = json.loads((root / CONFIG_FILE).read_text())
        if tuple(self.config.get("classes", ())) != CLASSES:
            raise SegmentationLoadError(f"{root / CONFIG_FILE}: classes {self.config.get('classes')} differ from "
                                        f"controllers.perception.classes.CLASSES {list(CLASSES)}")
        import torch
        from safetensors.torch import load_file

        from controllers.perception.model import TinyUNet

        self._torch = torch
        self.model = TinyUNet(len(CLASSES), tuple(self.config["widths"]))
        try:
            self.model.load_state_dict(load_file(str(root / WEIGHTS_FILE)))
        except (RuntimeError, OSError) as exc:
            raise SegmentationLoadError(f"{root / WEIGHTS_FILE} does not fit TinyUNet{tuple(self.config['widths'])}:"
                                        f" {exc}") from exc
        self.model.eval()
        self.input_size = tuple(self.config["input_size"])

    def segment(self, bmode: np.ndarray) -> np.ndarray:
        """Class image (H, W) uint8 (``classes.CLASSES``) of one B-mode frame (H, W) uint8, computed on
        ``THREADS`` intra-op threads (the caller's setting is restored)."""
        img = np.asarray(bmode)
        if img.shape != self.input_size:
            raise ValueError(f"B-mode frame of shape {img.shape}; the segmentation was trained on {self.input_size}")
        torch = self._torch
        before = torch.get_num_threads()
        if before != THREADS:
            torch.set_num_threads(THREADS)
        try:
            with torch.inference_mode():
                x = torch.from_numpy(img.astype(np.float32) / 255.0)[None, None]
                return self.model(x)[0].argmax(0).numpy().astype(np.uint8)
        finally:
            if before != THREADS:
                torch.set_num_threads(before)


_ATLASES: dict = {}


def atlas_for(task_id: int, T_atlas: np.ndarray):
    """The atlas StandardPlane (population-mean subject of some body type) whose pose is ``T_atlas``, and its
    subject. Raises ValueError if the pose is none of the atlas planes of the task."""
    key = (int(task_id), np.round(np.asarray(T_atlas, float), 6).tobytes())
    if key not in _ATLASES:
        for body_type, plane in atlas_planes(int(task_id)).items():  # the runner computed them before the episode
            if np.allclose(plane.T_torso_probe, T_atlas, atol=1e-6):
                _ATLASES[key] = (plane, mean_subject(body_type))
                break
        else:
            raise ValueError(f"the atlas plane given for task {task_id} is none of the atlas planes of body types "
                             f"{', '.join(BODY_TYPES)}")
    return _ATLASES[key]


class ImageQuality:
    """``visible_frac`` of a frame from the learned segmentation, the atlas and the estimated registration.

    Args:
        segmenter: a Segmenter (default: the shipped checkpoint).
    """

    def __init__(self, segmenter: Segmenter | None = None):
        self.segmenter = segmenter or Segmenter()

    def visible_frac(self, bmode: np.ndarray, task_id: int, T_atlas: np.ndarray,
                     T_torso_probe_est: np.ndarray) -> float:
        """Segmented target pixels within the task's ROI around the atlas landmark / the atlas's section, ≤ 1.

        Args:
            bmode: the frame (H, W) uint8.
            task_id: 1–5.
            T_atlas: the atlas plane's T_torso_probe (identifies the atlas subject).
            T_torso_probe_est: the probe pose in the *estimated* torso frame.
        """

        return self.share(self.segmenter.segment(bmode), task_id, T_atlas, T_torso_probe_est)

    def share(self, classes: np.ndarray, task_id: int, T_atlas: np.ndarray, T_torso_probe_est: np.ndarray,
              target_point: np.ndarray | None = None) -> float:
        """``visible_frac`` of a segmented frame (``Segmenter.segment``), its ROI round ``target_point`` (torso
        frame, estimated registration; default the atlas landmark: task 5's scanner passes the hilum it located,
        ``controllers.perception.hilum``)."""
        plane, atlas_subject = atlas_for(task_id, T_atlas)
        centre = plane.target_point if target_point is None else np.asarray(target_point, float)
        geometry = ImageGeometry(DEFAULT_PROBE, tuple(np.shape(classes)))
        seen = target_section_mask(classes, np.array(task_classes(target_labels(task_id))), geometry,
                                   np.asarray(T_torso_probe_est, float), centre, plane.tolerance.roi_m)
        return min(1.0, np.count_nonzero(seen) / expected_section_px(atlas_subject, task_id, classes.shape))

"""Episode videos: the side camera, the B-mode fan and the force trace, side by side, as an MP4 (PyAV, H.264).

:class:`VideoRecorder` is a subscriber of the loop (``scenarios.runner.subscribers``): at every 15 Hz step it
renders the side camera itself (so the video does not change what the policy observes or when cameras are
rendered for it), scan-converts the B-mode frame into its fan, draws the probe-axis force trace so far with the
3–8 N band, and encodes one video frame. ``forceu run --video FILE.mp4`` records one; the report links them.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from twin import spec

VIDEO_SIZE = (240, 320)  # side camera (H, W) in the video
PANEL_W = 320  # width of the B-mode and force panels
FORCE_MAX_N = 20.0  # top of the force panel's axis
SNAPSHOT_STEPS = (150, 200, 300)  # the B-mode frames the paper's Fig. 5 shows


def _force_panel(forces: list[float], t_end_s: float, h: int, w: int) -> np.ndarray:
    """The force trace so far (white), the 3–8 N band (green), 15 N (red) on a dark panel."""
    from PIL import Image, ImageDraw

    img = Image.new("RGB", (w, h), (20, 20, 28))
    draw = ImageDraw.Draw(img)
    y = lambda f: h - 14 - (h - 28) * min(max(f, 0.0), FORCE_MAX_N) / FORCE_MAX_N  # noqa: E731
    lo, hi = spec.FORCE_BAND_N
    draw.rectangle([0, y(hi), w, y(lo)], fill=(20, 70, 40))
    draw.line([0, y(spec.SOFT_FORCE_LIMIT_N), w, y(spec.SOFT_FORCE_LIMIT_N)], fill=(170, 40, 40))
    if len(forces) > 1:
        xs = np.linspace(4, w - 4, len(forces))
        draw.line([(float(x), float(y(f))) for x, f in zip(xs, forces)], fill=(240, 240, 240), width=2)
    draw.text((6, 4), f"force {forces[-1] if forces else 0.0:5.1f} N   t {t_end_s:4.1f} s", fill=(230, 230, 230))
    draw.text((6, h - 13), f"0 N (band 3-8 N green, 15 N red; axis to {FORCE_MAX_N:g} N)", fill=(150, 150, 150))
    return np.asarray(img)


def _fan(bmode: np.ndarray, geometry, h: int, w: int) -> np.ndarray:
    from PIL import Image

    from twin.ultrasound.geometry import scan_convert

    fan = scan_convert(bmode, geometry, width_px=w)
    img = Image.fromarray(fan).convert("RGB").resize((w, h))
    return np.asarray(img)


class VideoRecorder:
    """Writes ``path`` (MP4, 15 fps): side camera | B-mode fan | force trace, one frame per 15 Hz step; and beside
    it ``path.with_suffix(".npz")``: the search path (probe position in the torso frame per step), stage, force, and
    the B-mode frames at ``SNAPSHOT_STEPS`` and the last step (the data of the paper's Fig. 5)."""

    def __init__(self, path: str | Path, camera_size: tuple[int, int] = VIDEO_SIZE):
        self.path = Path(path)
        self.camera_size = tuple(camera_size)
        self.forces: list[float] = []
        self._container = None
        self._stream = None
        self.frames = 0
        self.geometry = None
        self.path_m: list[np.ndarray] = []
        self.stages: list[int] = []
        self.snapshots: dict[int, np.ndarray] = {}
        self.last_bmode: np.ndarray | None = None

    def on_episode_start(self, episode_spec: Any, info: dict) -> None:
        import av

        self.geometry = info["us_geometry"]
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._container = av.open(str(self.path), mode="w")
        self._stream = self._container.add_stream("libx264", rate=int(spec.POLICY_HZ))
        h, w = self.camera_size
        self._stream.height, self._stream.width = h + (h % 2), w + 2 * PANEL_W
        self._stream.pix_fmt = "yuv420p"
        self._stream.options = {"crf": "26", "preset": "veryfast"}

    def on_step(self, step: Any) -> None:
        import av

        h, w = self.camera_size
        side = step.obs.get(spec.SIDE_IMAGE)
        if side is None or tuple(side.shape[:2]) != (h, w):
            side = step.world.render_camera("side", (h, w))
        self.forces.append(float(step.normal_force_n))
        bmode = step.obs[spec.ULTRASOUND] if spec.ULTRASOUND in step.obs else step.frame.bmode
        self.path_m.append(np.asarray(step.T_torso_probe[:3, 3], float))
        self.stages.append(int(step.stage))
        self.last_bmode = bmode
        if step.step in SNAPSHOT_STEPS:
            self.snapshots[step.step] = np.asarray(bmode)
        frame = np.concatenate([side, _fan(bmode, self.geometry, h, PANEL_W), _force_panel(self.forces, step.t_s, h,
                                                                                    PANEL_W)], axis=1)
        if frame.shape[0] % 2:
            frame = np.concatenate([frame, frame[-1:]], axis=0)
        for packet in self._stream.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(frame), format="rgb24")):
            self._container.mux(packet)
        self.frames += 1

    def on_episode_end(self, result: Any) -> None:
        self.close()

    def close(self) -> None:
        """Flush and close the file (also after an error, so what was recorded stays playable)."""
        if self._container is None:
            return
        for packet in self._stream.encode():
            self._container.mux(packet)
        self._container.close()
        self._container = None
        steps = sorted(self.snapshots)
        np.savez_compressed(self.path.with_suffix(".npz"), path_m=np.asarray(self.path_m).reshape(-1, 3),
                            stage=np.asarray(self.stages, np.int8), force_n=np.asarray(self.forces),
                            snapshot_steps=np.asarray(steps, np.int64),
                            snapshots=np.asarray([self.snapshots[k] for k in steps]).reshape(
                                len(steps), *(self.last_bmode.shape if self.last_bmode is not None else (0, 0))),
                            last_bmode=self.last_bmode if self.last_bmode is not None else np.zeros((0, 0)),
                            fps=spec.POLICY_HZ)


"""``forceu preview``: PNGs a person can look at for one task and subject.

Writes into ``--out``:

* ``bmode_standard.png`` — the B-mode at the standard plane, pressed with ``--force`` (fan, scan-converted);
* ``bmode_lifted.png`` — the same pose lifted 5 mm off the skin (black: no coupling);
* ``bmode_off_plane.png`` — 3 cm along the plane normal, back on the skin;
* ``labels.png`` — the visible-structure label image of the standard plane, colour-coded, with a legend;
* ``bmode_raw.png`` — the policy's observation (rows = depth, columns = scan lines), enlarged;
* ``wrist.png``, ``side.png`` — the cameras with the arm placed at the standard plane (twin.world);
* ``preview.json`` — plane quality, coupling and the files written.

With ``--task all`` every task goes to ``DIR/task<N>/`` and ``DIR/montage.png`` shows the five standard planes
(B-mode above, visible labels below).

Example::

    forceu preview --task 4 --subject 2 --out out/preview
    forceu preview --task all --subject 1 --out docs/img/preview --no-cameras
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

FAN_WIDTH_PX = 512
BMODE_SIDE_RANGE_PX = (8, 1024)  # rows and scan lines of --size (the B-mode geometry refuses fewer than 8)
CAMERA_SIDE_RANGE_PX = (8, 2048)  # sides of --camera-size


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the options of ``forceu preview``."""
    parser.add_argument("--task", required=True, help="task id 1-5, its name, or 'all'")
    parser.add_argument("--subject", type=int, default=0, help="subject id (0-9 training pool, >= 10 held out)")
    parser.add_argument("--body-type", choices=("slim", "normal", "obese"), default=None,
                        help="override the subject's body type")
    parser.add_argument("--out", required=True, help="output directory (created)")
    parser.add_argument("--force", type=float, default=5.0, help="contact force at the standard plane [N]")
    parser.add_argument("--size", type=int, nargs=2, default=(128, 128), metavar=("H", "W"),
                        help="B-mode size (depth rows, scan lines)")
    parser.add_argument("--camera-size", type=int, nargs=2, default=(240, 320), metavar=("H", "W"),
                        help="size of the camera PNGs")
    parser.add_argument("--no-cameras", action="store_true", help="skip the PyBullet camera views")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")


def _save(img: np.ndarray, path: Path) -> str:
    from PIL import Image

    Image.fromarray(img).save(path)
    return path.name


def label_picture(labels: np.ndarray, geometry, width_px: int = FAN_WIDTH_PX) -> np.ndarray:
    """Colour-coded fan of a label image with a legend of the labels present (RGB uint8)."""
    from PIL import Image, ImageDraw

    from twin.anatomy.labels import LABEL_COLOURS, LABEL_NAMES, colour_table
    from twin.ultrasound import scan_convert

    fan = scan_convert(colour_table()[labels], geometry, width_px, nearest=True)
    present = [int(v) for v in np.unique(labels) if v != 0]
    row_h = 16
    legend = Image.new("RGB", (190, max(fan.shape[0], row_h * (len(present) + 1))), (20, 20, 20))
    draw = ImageDraw.Draw(legend)
    for k, lab in enumerate(present):
        name = LABEL_NAMES[lab]
        y = 6 + k * row_h
        draw.rectangle([6, y, 18, y + 11], fill=LABEL_COLOURS[name])
        draw.text((24, y - 1), name, fill=(230, 230, 230))
    h = max(fan.shape[0], legend.height)
    canvas = np.zeros((h, fan.shape[1] + legend.width, 3), np.uint8)
    canvas[:fan.shape[0], :fan.shape[1]] = fan
    canvas[:legend.height, fan.shape[1]:] = np.asarray(legend)
    return canvas


def make_preview(task_id: int, subject_id: int, out: Path, force_n: float = 5.0, size=(128, 128),
                 body_type: str | None = None, cameras: bool = True, camera_size=(240, 320)) -> dict:
    """Write the preview PNGs and return a summary (see the module docstring)."""
    from twin.anatomy import make_subject
    from twin.views import standard_plane
    from twin.views.planes import contact_onset, pose_at_force
    from twin.breathing import Breathing
    from twin.ultrasound import UltrasoundSimulator, scan_convert
    from twin.views import plane_quality

    subject = make_subject(subject_id, body_type)
    plane = standard_plane(subject, task_id)
    sim = UltrasoundSimulator(subject, size=tuple(size), breathing=Breathing("none"))
    T_std = pose_at_force(subject, plane.T_torso_probe, force_n)
    T_lift = plane.T_torso_probe.copy()
    T_lift[:3, 3] -= 0.005 * T_lift[:3, 2]
    T_off = plane.T_torso_probe.copy()
    T_off[:3, 3] = contact_onset(subject.shape, T_off[:3, :3], T_off[:3, 3] + 0.03 * T_off[:3, 1])
    T_off = pose_at_force(subject, T_off, force_n)
    out.mkdir(parents=True, exist_ok=True)
    files, summary = [], {"task": task_id, "subject": subject.name, "body_type": subject.body_type,
                          "force_n": force_n, "T_torso_probe": np.round(plane.T_torso_probe, 5).tolist()}
    for name, T, f in (("standard", T_std, force_n), ("lifted", T_lift, 0.0), ("off_plane", T_off, force_n)):
        frame = sim.render(T, f)
        fan = scan_convert(frame.bmode, sim.geometry, FAN_WIDTH_PX)
        files.append(_save(fan, out / f"bmode_{name}.png"))
        q = plane_quality(frame.labels, subject, task_id, T)
        summary[name] = {"coupled_frac": frame.coupled_frac, "mean_brightness": float(frame.bmode.mean()),
                         "visible_frac": q.visible_frac, "angle_err_deg": float(np.degrees(q.angle_err_rad)),
                         "offset_err_mm": q.offset_err_m * 1e3, "ok": q.ok}
        if name == "standard":
            files.append(_save(label_picture(frame.labels, sim.geometry), out / "labels.png"))
            raw = np.kron(frame.bmode, np.ones((3, 3), np.uint8))
            files.append(_save(raw, out / "bmode_raw.png"))
    if cameras:
        summary["cameras"] = _cameras(subject, plane.T_torso_probe, force_n, out, camera_size, files)
    summary["files"] = files
    (out / "preview.json").write_text(json.dumps(summary, indent=1))
    return summary


def _cameras(subject, T_torso_probe, force_n, out: Path, camera_size, files) -> dict:
    """Place the arm at the pose with the world's IK and contact, save wrist and side views."""
    try:
        from twin.world import ScannerWorld
    except ImportError as exc:  # the world is optional for the ultrasound previews
        return {"skipped": f"twin.world unavailable: {exc}"}
    world = ScannerWorld()
    try:
        world.reset(seed=0, subject=subject, lying_position="nominal")
        reached = world.place_probe(T_torso_probe, force_n)
        for name in ("wrist", "side"):
            files.append(_save(world.render_camera(name, tuple(camera_size)), out / f"{name}.png"))
        return {"ik_success": bool(reached), "contact_force_n": float(world.contact.normal_force_n)}
    finally:
        world.close()


def montage(subject_id: int, body_type: str | None, force_n: float, size, width_px: int = 300) -> np.ndarray:
    """The five standard planes side by side: B-mode fans above, visible-label fans below (RGB uint8)."""
    from twin.anatomy import make_subject
    from twin.views import standard_plane
    from twin.anatomy.labels import colour_table
    from twin.views.planes import pose_at_force
    from twin.breathing import Breathing
    from twin.ultrasound import UltrasoundSimulator, scan_convert

    subject = make_subject(subject_id, body_type)
    sim = UltrasoundSimulator(subject, size=tuple(size), breathing=Breathing("none"))
    columns = []
    for task_id in range(1, 6):
        frame = sim.render(pose_at_force(subject, standard_plane(subject, task_id).T_torso_probe, force_n), force_n)
        fan = scan_convert(frame.bmode, sim.geometry, width_px)
        lab = scan_convert(colour_table()[frame.labels], sim.geometry, width_px, nearest=True)
        columns.append(np.concatenate([np.repeat(fan[..., None], 3, axis=2), lab], axis=0))
    return np.concatenate(columns, axis=1)


def main(args: argparse.Namespace) -> int:
    """Run ``forceu preview``."""
    from twin.errors import UsageError
    from twin.errors import UnknownNameError
    from twin.tasks import task_by_name

    from scenarios.commands.checks import check_number, check_output_dir, check_size, check_subject
    from twin.spec import HARD_FORCE_LIMIT_N

    check_subject("--subject", args.subject)
    check_number("--force", args.force, 0.0, HARD_FORCE_LIMIT_N, "N (the twin's hard force limit)")
    check_size("--size", args.size, *BMODE_SIDE_RANGE_PX)  # before memory is spent on it (100000² is 10 GB)
    check_size("--camera-size", args.camera_size, *CAMERA_SIDE_RANGE_PX)
    out = Path(args.out)
    check_output_dir("--out", out)  # an existing file, a path under a file, a read-only folder
    try:
        tasks = [1, 2, 3, 4, 5] if str(args.task).strip() == "all" else [task_by_name(args.task).id]
    except UnknownNameError as exc:
        raise UnknownNameError("task", exc.name, [*exc.valid, "all"]) from None
    summaries = []
    try:
        for task_id in tasks:
            target = out / f"task{task_id}" if len(tasks) > 1 else out
            summaries.append(make_preview(task_id, args.subject, target, args.force, tuple(args.size),
                                          args.body_type, not args.no_cameras, tuple(args.camera_size)))
        if len(tasks) > 1:
            _save(montage(args.subject, args.body_type, args.force, tuple(args.size)), out / "montage.png")
    except ValueError as exc:  # e.g. a negative subject id (twin.anatomy raises a plain ValueError)
        raise UsageError(str(exc)) from exc
    if args.json:
        print(json.dumps(summaries[0] if len(summaries) == 1 else summaries, indent=1))
        return 0
    for summary in summaries:
        std = summary["standard"]
        print(f"{summary['subject']} ({summary['body_type']}) task {summary['task']}: visible "
              f"{std['visible_frac']:.2f}, coupled {std['coupled_frac']:.2f}, ok {std['ok']}; "
              f"wrote {len(summary['files'])} files")
    print(f"output in {out}")
    return 0

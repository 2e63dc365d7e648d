"""The standard views: each subject's standard planes, their acoustic windows, and how good a frame's view is.

Above both ``twin.anatomy`` (the body) and ``twin.ultrasound`` (the image): a standard plane is chosen from the
subject's anatomy where the simulated image shows the target best (the acoustic window), and a frame's quality is
measured against that plane. The success rule that reads the quality is ``twin.tasks.Task.evaluate``.

* :mod:`~twin.views.planes` — ``standard_plane``, ``atlas_plane``, ``plane_error``, the window choice;
* :mod:`~twin.views.breath` — the target landmark through a breath (the breath-long offset, the centre shift);
* :mod:`~twin.views.windows` — the clear acoustic window nearest the atlas (a labeller's alternative target);
* :mod:`~twin.views.quality` — ``plane_quality``: visible fraction, angle and offset of one frame;
* :mod:`~twin.views.bench` — the B-mode render time at the standard planes.

Usage::

    from twin.anatomy import make_subject
    from twin.views import standard_plane
    subject = make_subject(3)                      # training pool 0-9, held-out >= 10
    plane = standard_plane(subject, task_id=4)     # left kidney long axis
    plane.T_torso_probe                            # 4x4 target probe_tip pose (torso frame)
"""

from twin.views.planes import StandardPlane, atlas_plane, atlas_planes, plane_error, pose_at_force, standard_plane
from twin.views.quality import PlaneQuality, expected_section_px, plane_quality

__all__ = ["StandardPlane", "atlas_plane", "atlas_planes", "plane_error", "pose_at_force", "standard_plane", "PlaneQuality",
           "expected_section_px", "plane_quality"]

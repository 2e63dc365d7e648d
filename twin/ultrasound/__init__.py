"""B-mode ultrasound synthesis for the twin: convex-probe geometry, contact coupling, tissue echoes, plane quality.

Usage::

    from twin.anatomy import make_subject, standard_plane
    from twin.ultrasound import UltrasoundSimulator
    subject = make_subject(0)
    sim = UltrasoundSimulator(subject)
    frame = sim.render(standard_plane(subject, 1).T_torso_probe, contact_force_n=5.0)
    frame.bmode  # (128, 128) uint8, rows = depth, columns = scan lines
"""

from twin.ultrasound.geometry import ImageGeometry, scan_convert
from twin.ultrasound.simulator import UltrasoundFrame, UltrasoundSimulator

__all__ = ["ImageGeometry", "scan_convert", "UltrasoundFrame", "UltrasoundSimulator", "PlaneQuality",
           "plane_quality", "pose_at_force"]


def __getattr__(name):
    if name in ("PlaneQuality", "plane_quality", "pose_at_force"):
        from twin.ultrasound import quality

        return getattr(quality, name)
    raise AttributeError(f"module 'twin.ultrasound' has no attribute {name!r}")

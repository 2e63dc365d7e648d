"""B-mode ultrasound synthesis for the twin: convex-probe geometry, contact coupling, tissue echoes (a frame's
plane quality: ``twin.views``).

Usage::

    from twin.anatomy import make_subject
    from twin.ultrasound import UltrasoundSimulator
    from twin.views import standard_plane
    subject = make_subject(0)
    sim = UltrasoundSimulator(subject)
    frame = sim.render(standard_plane(subject, 1).T_torso_probe, contact_force_n=5.0)
    frame.bmode  # (128, 128) uint8, rows = depth, columns = scan lines
"""

from twin.ultrasound.geometry import ImageGeometry, scan_convert
from twin.ultrasound.simulator import UltrasoundFrame, UltrasoundSimulator

__all__ = ["ImageGeometry", "scan_convert", "UltrasoundFrame", "UltrasoundSimulator"]

"""Per-subject anatomical parameters and the layout map from the reference body to a subject's torso.

Organ positions are written once for a reference adult (the mean ``normal`` subject: TorsoShape defaults, 20 mm
subcutaneous fat, 12 mm muscle) and mapped into each subject's abdominal cavity: x (cranio-caudal) scales with
the trunk length about the umbilicus, y with the inner half-width of the cavity, z between the posterior floor
(back muscles above the bed) and the inner anterior wall. Organ *sizes* vary on their own (AnatomyParams), not
with the body habitus: an obese subject has more fat, not a larger liver.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from twin.body import TorsoShape

REF_SHAPE = TorsoShape()
REF_FAT_M = 0.020
REF_MUSCLE_M = 0.012
REF_SKIN_M = 0.002
REF_FLOOR_M = 0.020  # height of the cavity's posterior floor above the bed top (back muscles) [m]
REF_X_M = 0.10  # cranio-caudal level where the cavity's anterior wall is measured (upper abdomen)


def inner_top(shape: TorsoShape, wall_m: float, x: float = REF_X_M) -> float:
    """Height above the bed of the inner anterior wall at body coordinate x [m]."""
    _, b, _ = shape.semi_axes(x)
    return shape.centre_height_m + float(b) - wall_m


@dataclass(frozen=True)
class AnatomyParams:
    """Variable anatomy of one subject (reference values = the mean normal subject).

    Attributes:
        length_scale: trunk length factor (cranio-caudal positions scale about the umbilicus).
        liver_scale: size factor of the liver; liver_dx_m: cranio-caudal shift of the liver [m].
        left_lobe_scale: size factor of the left lobe.
        kidney_left_m, kidney_right_m: (3,) shifts of the kidney centres [m].
        kidney_length_m: (left, right) bipolar lengths [m]; kidney_width_m: width [m].
        kidney_medial_tilt_rad, kidney_posterior_tilt_rad: upper pole medial / posterior tilt of the long axis.
        kidney_hilum_rotation_rad: rotation of the hilum towards anterior about the long axis.
        aorta_radius_m, aorta_dy_m: aortic radius and lateral offset (+ left) [m]; ivc_radius_m.
        spleen_scale: size factor of the spleen.
        rib_dx_m: cranio-caudal shift of the rib cage [m].
        gas_seed: seed of the bowel-gas pockets.
    """

    length_scale: float = 1.0
    liver_scale: float = 1.0
    liver_dx_m: float = 0.0
    left_lobe_scale: float = 1.0
    kidney_left_m: tuple = (0.0, 0.0, 0.0)
    kidney_right_m: tuple = (0.0, 0.0, 0.0)
    kidney_length_m: tuple = (0.110, 0.108)
    kidney_width_m: float = 0.052
    kidney_medial_tilt_rad: float = math.radians(12.0)
    kidney_posterior_tilt_rad: float = math.radians(15.0)
    kidney_hilum_rotation_rad: float = math.radians(30.0)
    aorta_radius_m: float = 0.0105
    aorta_dy_m: float = 0.012
    ivc_radius_m: float = 0.0110
    spleen_scale: float = 1.0
    rib_dx_m: float = 0.0
    gas_seed: int = 0


@dataclass(frozen=True)
class Layout:
    """Maps reference-body torso coordinates into one subject's torso frame."""

    sx: float
    ky: float
    kz: float
    floor_m: float

    @classmethod
    def for_subject(cls, shape: TorsoShape, wall_m: float, length_scale: float, floor_m: float) -> "Layout":
        """The layout of a subject from its skin, wall thickness, trunk length factor and posterior floor."""
        ref_wall = REF_SKIN_M + REF_FAT_M + REF_MUSCLE_M
        ky = (shape.half_width_m - wall_m) / (REF_SHAPE.half_width_m - ref_wall)
        kz = (inner_top(shape, wall_m) - floor_m) / (inner_top(REF_SHAPE, ref_wall) - REF_FLOOR_M)
        return cls(length_scale, ky, kz, floor_m)

    def point(self, p) -> np.ndarray:
        """Map a reference point [m] into the subject's torso frame."""
        x, y, z = p
        return np.array([x * self.sx, y * self.ky, self.floor_m + (z - REF_FLOOR_M) * self.kz])

    def vector(self, v) -> np.ndarray:
        """Map a reference direction (normalised after the anisotropic scaling)."""
        w = np.array([v[0] * self.sx, v[1] * self.ky, v[2] * self.kz])
        return w / np.linalg.norm(w)

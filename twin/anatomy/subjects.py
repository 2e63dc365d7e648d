"""Seeded subjects: body type, torso shape, tissue stiffness and organ anatomy, deterministic from an id.

Ids 0–9 are the training pool, a mix of body types like the paper's 10 subjects (3 slim, 4 normal, 3 obese);
any other id ≥ 10 is a new subject never seen in training (held-out evaluation), whose body type is drawn from
the id unless given. Every random quantity is a truncated normal (±2 σ) around its body type's mean:

* torso (twin/body.py BODY_SHAPES): width, depth and centre height ±4 % (σ), abdominal bulge ±4 mm;
* subcutaneous fat at the umbilicus 10 ± 2 / 20 ± 3 / 40 ± 6 mm (slim / normal / obese; Armellini et al. 1990),
  wall muscle 10 / 12 / 13 ± 1.5 mm (rectus abdominis thickness by ultrasound, ~10–13 mm in adults);
* tissue contact law (twin/contact.py TISSUE_BY_BODY): scale ±8 %, exponential rate ±6 %; the wall's Young's
  modulus for the probe's contact patch 30 / 20 / 12 kPa ±10 % (docs/design.md, "Tissue and contact": 20–50 kPa, fat
  softer);
* organs (twin/anatomy/params.py): trunk length ±4 %, liver size ±6 % and position ±8 mm, kidney positions
  ±10 / 5 / 4 mm (x / y / z), lengths 11.0 / 10.8 ± 0.7 cm, tilts 12 ± 4° and 15 ± 4°, hilum rotation 30 ± 6°,
  aortic radius 10.5 ± 1 mm, IVC 11 ± 1.2 mm, spleen ±8 %, rib cage ±6 mm, and the bowel-gas pockets.

The skin the ultrasound sees is ``subject.shape``, the same TorsoShape the contact physics presses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import lru_cache

import numpy as np

from twin.anatomy.organs import Anatomy
from twin.anatomy.params import REF_FLOOR_M, REF_SHAPE, REF_SKIN_M, AnatomyParams, Layout, inner_top
from twin.anatomy.ribs import XIPHOID_TIP_X_M, build_ribcage
from twin.anatomy.viscera import build_viscera
from twin.body import BODY_SHAPES, TorsoShape
from twin.contact import TISSUE_BY_BODY, TissueContact
from twin.spec import BODY_TYPES

POOL_BODY_TYPES = ("slim", "normal", "obese", "normal", "slim", "normal", "obese", "slim", "normal", "obese")
N_TRAINING_SUBJECTS = len(POOL_BODY_TYPES)

# body type -> (mean, sd) of the wall and stiffness parameters
FAT_M = {"slim": (0.010, 0.002), "normal": (0.020, 0.003), "obese": (0.040, 0.006)}
MUSCLE_M = {"slim": (0.010, 0.0015), "normal": (0.012, 0.0015), "obese": (0.013, 0.0015)}
WALL_MODULUS_PA = {"slim": 30e3, "normal": 20e3, "obese": 12e3}
FLOOR_M = {"slim": 0.016, "normal": REF_FLOOR_M, "obese": 0.028}


@dataclass(eq=False)
class Subject:
    """One patient.

    Attributes:
        id: subject id (−1 for a population-mean atlas subject).
        body_type: ``slim``, ``normal`` or ``obese``.
        shape: the skin (shared with the contact physics and cameras).
        tissue: the contact force law of this subject.
        fat_thickness_m, muscle_thickness_m, skin_thickness_m: wall layers [m].
        wall_modulus_pa: Young's modulus of the abdominal wall for the probe's contact patch [Pa].
        params: the anatomical parameters the organs were built from.
        anatomy: organs, layers, landmarks.
    """

    id: int
    body_type: str
    shape: TorsoShape
    tissue: TissueContact
    fat_thickness_m: float
    muscle_thickness_m: float
    skin_thickness_m: float
    wall_modulus_pa: float
    params: AnatomyParams
    anatomy: Anatomy
    cache: dict = field(default_factory=dict, repr=False)  # per-subject memo (standard planes, expected areas)

    @property
    def name(self) -> str:
        """``subject-<id>`` or ``atlas-<body type>``."""
        return f"atlas-{self.body_type}" if self.id < 0 else f"subject-{self.id}"

    @property
    def organs(self) -> list:
        """The organ primitives in paint order."""
        return self.anatomy.primitives

    @property
    def held_out(self) -> bool:
        """True for subjects outside the training pool (ids ≥ 10)."""
        return self.id >= N_TRAINING_SUBJECTS


class _Draw:
    """Truncated-normal draws (±2 σ); with ``rng=None`` every draw returns its mean (the population mean)."""

    def __init__(self, rng: np.random.Generator | None):
        self.rng = rng

    def __call__(self, mean: float, sd: float) -> float:
        if self.rng is None or sd == 0.0:
            return float(mean)
        return float(mean + sd * np.clip(self.rng.standard_normal(), -2.0, 2.0))


def _build(subject_id: int, body_type: str, rng: np.random.Generator | None) -> Subject:
    g = _Draw(rng)
    base = BODY_SHAPES[body_type]
    shape = replace(base, half_width_m=base.half_width_m * g(1, 0.04), half_depth_m=base.half_depth_m * g(1, 0.04),
                    centre_height_m=base.centre_height_m * g(1, 0.04),
                    bulge_m=max(0.0, g(base.bulge_m, 0.004 if base.bulge_m > 0 else 0.0)),
                    bulge_x_m=g(base.bulge_x_m, 0.015))
    t0 = TISSUE_BY_BODY[body_type]
    tissue = replace(t0, scale_n=t0.scale_n * g(1, 0.08), rate_per_m=t0.rate_per_m * g(1, 0.06))
    fat, muscle = g(*FAT_M[body_type]), g(*MUSCLE_M[body_type])
    skin = REF_SKIN_M
    modulus = WALL_MODULUS_PA[body_type] * g(1, 0.10)
    deg = math.radians
    params = AnatomyParams(
        length_scale=g(1, 0.04), liver_scale=g(1, 0.06), liver_dx_m=g(0, 0.008), left_lobe_scale=g(1, 0.10),
        kidney_left_m=(g(0, 0.010), g(0, 0.005), g(0, 0.004)), kidney_right_m=(g(0, 0.010), g(0, 0.005), g(0, 0.004)),
        kidney_length_m=(g(0.110, 0.007), g(0.108, 0.007)), kidney_width_m=g(0.052, 0.003),
        kidney_medial_tilt_rad=g(deg(12), deg(4)), kidney_posterior_tilt_rad=g(deg(15), deg(4)),
        kidney_hilum_rotation_rad=g(deg(30), deg(6)), aorta_radius_m=g(0.0105, 0.001), aorta_dy_m=g(0.012, 0.003),
        ivc_radius_m=g(0.011, 0.0012), spleen_scale=g(1, 0.08), rib_dx_m=g(0, 0.006),
        gas_seed=int(rng.integers(1 << 30)) if rng is not None else 0)
    wall = skin + fat + muscle
    layout = Layout.for_subject(shape, wall, params.length_scale, FLOOR_M[body_type])
    ref_wall = REF_SKIN_M + 0.020 + 0.012
    prims, marks, groups = build_viscera(params, layout, inner_top(REF_SHAPE, ref_wall))
    ribs, margin = build_ribcage(shape, params.length_scale, params.rib_dx_m, skin + fat + 0.4 * muscle + 0.006,
                                 fat, skin)
    marks["xiphoid_tip_skin"], _ = shape.surface_point(XIPHOID_TIP_X_M * params.length_scale + params.rib_dx_m, 0.0)
    anatomy = Anatomy(shape, prims + ribs, skin, fat, muscle, marks, groups, margin)
    return Subject(subject_id, body_type, shape, tissue, fat, muscle, skin, modulus, params, anatomy)


def subject_body_type(subject_id: int) -> str:
    """The body type :func:`make_subject` gives subject ``subject_id`` (no override), without building it: the
    pool's for ids 0-9, else drawn from the id (the first draw of the subject's generator)."""
    subject_id = int(subject_id)
    if subject_id < N_TRAINING_SUBJECTS:
        return POOL_BODY_TYPES[subject_id]
    return BODY_TYPES[int(np.random.default_rng([subject_id, 0xF0CE]).integers(len(BODY_TYPES)))]


@lru_cache(maxsize=64)
def make_subject(subject_id: int, body_type: str | None = None) -> Subject:
    """The subject with this id (deterministic; cached, treat it as read-only).

    Args:
        subject_id: 0–9 training pool, ≥ 10 held-out subjects.
        body_type: override of the body type (default: the pool's for ids 0–9, drawn from the id otherwise).

    Raises:
        ValueError: negative id or unknown body type (the message lists the valid ones).
    """
    subject_id = int(subject_id)
    if subject_id < 0:
        raise ValueError(f"subject id must be >= 0 (0-{N_TRAINING_SUBJECTS - 1} training pool, "
                         f">= {N_TRAINING_SUBJECTS} held out); got {subject_id}")
    if body_type is not None and body_type not in BODY_TYPES:
        raise ValueError(f"unknown body type {body_type!r}; valid: {', '.join(BODY_TYPES)}")
    rng = np.random.default_rng([subject_id, 0xF0CE])
    drawn = BODY_TYPES[int(rng.integers(len(BODY_TYPES)))]
    if body_type is None:
        body_type = POOL_BODY_TYPES[subject_id] if subject_id < N_TRAINING_SUBJECTS else drawn
    return _build(subject_id, body_type, rng)


@lru_cache(maxsize=8)
def mean_subject(body_type: str) -> Subject:
    """The population-mean subject of a body type (every parameter at its mean; id −1): the atlas."""
    if body_type not in BODY_TYPES:
        raise ValueError(f"unknown body type {body_type!r}; valid: {', '.join(BODY_TYPES)}")
    return _build(-1, body_type, None)

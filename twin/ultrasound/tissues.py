"""Acoustic properties of each tissue label (docs/design.md, "Acoustics", and the sources cited there).

* ``echo_db``: mean diffuse backscatter relative to liver parenchyma. Ordering as seen clinically: renal sinus
  fat and perirenal fat brighter than liver, spleen and pancreas about equal or slightly brighter, renal cortex
  hypoechoic to liver, muscle and subcutaneous fat darker, blood and bile anechoic.
* ``atten``: attenuation [dB/cm/MHz]: soft tissue 0.54, liver 0.50, fat 0.63, kidney 1.0, muscle 0.96–1.40
  (1.1 used), blood 0.18, bile ~0.05; bone ~20 and gas are treated as opaque (shadowing).
* ``impedance``: characteristic acoustic impedance [MRayl] (fat 1.38, liver 1.65, kidney 1.65, muscle 1.70,
  blood 1.61, bone 7.8, air 0.0004): specular reflection R = ((Z2 − Z1)/(Z2 + Z1))² at interfaces.
* ``texture``: exponent on the speckle intensity (1 = fully developed speckle; > 1 a coarser, more
  heterogeneous texture: bowel, fat lobules, sinus fat); ``grain``: spatial frequency factor of the speckle
  (< 1 coarser grains); ``wall``: extra specular gain of the tissue's boundary (echogenic portal-vein walls,
  arterial walls, the gallbladder wall).
"""

from __future__ import annotations

import numpy as np

from twin.anatomy.labels import LABELS, N_LABELS
from twin.anatomy.organs import GROUPS

# label: (echo_db, atten dB/cm/MHz, impedance MRayl, texture, grain, wall)
_BLOOD = (-45.0, 0.18, 1.61, 1.0, 1.0, 1.0)
TISSUES: dict[str, tuple[float, float, float, float, float, float]] = {
    "none": (-99.0, 0.0, 0.0004, 1.0, 1.0, 1.0),
    "skin": (5.0, 1.0, 1.60, 1.0, 1.2, 1.0),
    "fat": (-11.0, 0.63, 1.38, 1.8, 0.55, 1.0),
    "muscle": (-7.0, 1.1, 1.70, 1.0, 1.0, 1.0),
    "soft_tissue": (-1.0, 0.6, 1.62, 1.7, 0.75, 1.0),
    "liver": (0.0, 0.50, 1.65, 1.0, 1.0, 8.0),
    "hepatic_vein": _BLOOD,
    "portal_vein": _BLOOD[:5] + (25.0,),
    "gallbladder": (-50.0, 0.05, 1.52, 1.0, 1.0, 4.0),
    "aorta": _BLOOD[:5] + (6.0,),
    "ivc": _BLOOD[:5] + (2.0,),
    "left_kidney": (-5.0, 1.0, 1.65, 1.0, 1.0, 1.0),
    "left_renal_sinus": (5.0, 0.8, 1.45, 1.7, 0.65, 1.0),
    "right_kidney": (-5.0, 1.0, 1.65, 1.0, 1.0, 1.0),
    "right_renal_sinus": (5.0, 0.8, 1.45, 1.7, 0.65, 1.0),
    "renal_vessel": _BLOOD[:5] + (3.0,),
    "perirenal_fat": (2.0, 0.63, 1.40, 1.5, 0.7, 1.0),
    "spleen": (1.0, 0.50, 1.66, 1.0, 1.1, 1.0),
    "pancreas": (2.0, 0.60, 1.64, 1.3, 0.9, 1.0),
    "psoas": (-8.0, 1.1, 1.70, 1.0, 1.0, 1.0),
    "vertebra": (-10.0, 20.0, 7.8, 1.0, 1.0, 1.0),
    "rib": (-10.0, 20.0, 7.8, 1.0, 1.0, 1.0),
    "cartilage": (-18.0, 2.0, 1.85, 1.0, 1.0, 1.0),
    "bowel_gas": (-99.0, 300.0, 0.0004, 1.0, 1.0, 1.0),
    "lung": (-99.0, 300.0, 0.0004, 1.0, 1.0, 1.0),
    "heart": (-8.0, 0.6, 1.62, 1.4, 0.6, 1.0),
    "stomach": (-6.0, 0.5, 1.60, 1.6, 0.6, 1.0),
    "sternum": (-10.0, 20.0, 7.8, 1.0, 1.0, 1.0),
    "artery": _BLOOD[:5] + (4.0,),
}
GAS_LABELS = (LABELS["bowel_gas"], LABELS["lung"])
MOTION_GROUP = {"liver": ("liver", "hepatic_vein", "portal_vein", "gallbladder", "spleen", "lung", "heart"),
                "kidney": ("left_kidney", "left_renal_sinus", "right_kidney", "right_renal_sinus", "renal_vessel",
                           "perirenal_fat")}


class TissueTable:
    """Per-label lookup arrays (indexed by the uint8 label image)."""

    def __init__(self):
        n = 256
        self.echo = np.zeros(n, np.float32)
        self.atten = np.zeros(n, np.float32)
        self.impedance = np.full(n, 1.6, np.float32)
        self.texture = np.ones(n, np.float32)
        self.grain = np.ones(n, np.float32)
        self.wall = np.ones(n, np.float32)
        self.group = np.zeros(n, np.int64)
        self.gas = np.zeros(n, bool)
        for name, (echo_db, att, z, tex, grain, wall) in TISSUES.items():
            i = LABELS[name]
            self.echo[i] = 0.0 if echo_db <= -90 else 10.0 ** (echo_db / 10.0)
            self.atten[i], self.impedance[i], self.texture[i], self.grain[i], self.wall[i] = att, z, tex, grain, wall
        for group, names in MOTION_GROUP.items():
            for name in names:
                self.group[LABELS[name]] = GROUPS.index(group)
        self.gas[list(GAS_LABELS)] = True
        # label-pair tables: specular reflection coefficient (intensity) with wall gains, two-way transmission
        z1, z2 = self.impedance[:, None], self.impedance[None, :]
        refl = ((z2 - z1) / (z2 + z1)) ** 2
        self.reflection = (refl * np.maximum(self.wall[:, None], self.wall[None, :])).astype(np.float32)
        self.transmission_db = (-20.0 * np.log10(np.maximum(1.0 - refl, 1e-9))).astype(np.float32)  # two-way loss
        assert N_LABELS <= n

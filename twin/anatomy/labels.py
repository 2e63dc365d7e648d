"""Tissue label ids of the anatomy and of the ultrasound label image (uint8), with display colours.

Label 0 means "no tissue / no image": outside the body (gel, air, below the bed) in the anatomy, and in the
label image of a scan also where no echo reaches (uncoupled elements, acoustic shadow).
"""

from __future__ import annotations

# name -> id; ids are stable (stored in datasets), append new ones at the end
LABELS: dict[str, int] = {
    "none": 0,
    "skin": 1,
    "fat": 2,  # subcutaneous fat
    "muscle": 3,  # abdominal / chest wall muscle (incl. intercostals, paraspinal muscles)
    "soft_tissue": 4,  # bowel and mesentery filling the abdominal cavity
    "liver": 5,
    "hepatic_vein": 6,
    "portal_vein": 7,
    "gallbladder": 8,
    "aorta": 9,
    "ivc": 10,
    "left_kidney": 11,  # renal parenchyma (cortex + medulla)
    "left_renal_sinus": 12,
    "right_kidney": 13,
    "right_renal_sinus": 14,
    "renal_vessel": 15,
    "perirenal_fat": 16,
    "spleen": 17,
    "pancreas": 18,
    "psoas": 19,
    "vertebra": 20,
    "rib": 21,
    "cartilage": 22,  # costal cartilage
    "bowel_gas": 23,
    "lung": 24,
    "heart": 25,
    "stomach": 26,
    "sternum": 27,  # sternum and xiphoid process
    "artery": 28,  # coeliac trunk and superior mesenteric artery
}
LABEL_NAMES: dict[int, str] = {v: k for k, v in LABELS.items()}
N_LABELS = max(LABELS.values()) + 1

# RGB display colours of the label image (preview and docs)
LABEL_COLOURS: dict[str, tuple[int, int, int]] = {
    "none": (0, 0, 0), "skin": (250, 220, 200), "fat": (240, 200, 90), "muscle": (190, 70, 70),
    "soft_tissue": (120, 110, 100), "liver": (150, 75, 40), "hepatic_vein": (60, 90, 230),
    "portal_vein": (120, 160, 255), "gallbladder": (40, 200, 60), "aorta": (230, 30, 30), "ivc": (40, 40, 200),
    "left_kidney": (200, 120, 200), "left_renal_sinus": (255, 230, 130), "right_kidney": (170, 100, 170),
    "right_renal_sinus": (230, 210, 120), "renal_vessel": (255, 60, 160), "perirenal_fat": (250, 240, 180),
    "spleen": (160, 40, 110), "pancreas": (230, 170, 120), "psoas": (150, 50, 50), "vertebra": (255, 255, 255),
    "rib": (235, 235, 235), "cartilage": (170, 220, 220), "bowel_gas": (40, 230, 230), "lung": (120, 200, 250),
    "heart": (200, 0, 60), "stomach": (180, 150, 80), "sternum": (255, 255, 210), "artery": (255, 120, 0),
}

# the structures each task's target organ stands for (twin.tasks.Task.organ -> label ids)
ORGAN_LABELS: dict[str, tuple[int, ...]] = {
    "aorta": (LABELS["aorta"],),
    "liver": (LABELS["liver"],),
    "left_kidney": (LABELS["left_kidney"], LABELS["left_renal_sinus"]),
    "right_kidney": (LABELS["right_kidney"], LABELS["right_renal_sinus"]),
}


def colour_table():
    """(N_LABELS, 3) uint8 array of label colours, indexable by a label image."""
    import numpy as np

    table = np.zeros((256, 3), dtype=np.uint8)
    for name, rgb in LABEL_COLOURS.items():
        table[LABELS[name]] = rgb
    return table

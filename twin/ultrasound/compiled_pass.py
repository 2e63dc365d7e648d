"""The B-mode label pass on the compiled tick (``FORCEU_TICK=compiled``; ``twin.fast``): the sample points, the
labels and interface cosines, and the acoustic shadows of ``twin.ultrasound.simulator.UltrasoundSimulator`` in the
numba kernels of ``twin.ultrasound.kernels``, bit for bit its numpy reference (``_labels_reference``, the numpy
branch of ``_shadows``), which ``FORCEU_TICK=python`` runs (docs/twin.md, "Bit-identical cuts in an episode's CPU").

``CompiledLabelPass`` is a mixin of ``UltrasoundSimulator``: it reads the simulator's geometry, subject, packed
anatomy and tables, and its ``_rows_of`` where a kernel hands back to numpy's search.
"""

from __future__ import annotations

import numpy as np

from twin.anatomy.labels import LABELS
from twin.ultrasound.raycast import intersect


class CompiledLabelPass:
    """The simulator's label pass in kernels (see the module docstring)."""

    def _sample_points_compiled(self, t_skin: np.ndarray, O: np.ndarray, U: np.ndarray):
        """``G`` and ``P`` of ``_label_image`` in a kernel (``twin.ultrasound.kernels.sample_points``), bit for bit."""
        from twin.ultrasound.kernels import sample_points

        h, w = self.geometry.size
        G, P = np.empty((h, w)), np.empty((h, w, 3), np.float32)
        sample_points(self._depths_col[:, 0], self._decay_col[:, 0], t_skin, O, U, G, P)
        return G, P

    def _labels_compiled(self, G, P, depth, ang, idx, offsets, O, U) -> np.ndarray:
        """``_labels_reference`` in two kernels (``twin.ultrasound.kernels``), bit for bit."""
        from twin.ultrasound.kernels import paint_labels, row_intervals

        anat, (h, w) = self.subject.anatomy, self.geometry.size
        if idx.size:
            t0, t1, c0, c1 = intersect(self.pack, idx, offsets, O, U)
            r_in, r_out = np.empty(t0.shape, np.intp), np.empty(t0.shape, np.intp)
            if not row_intervals(G, t0, t1, r_in, r_out):  # G's stacked columns unsorted: numpy's search
                r_in, r_out = self._rows_of(G, t0, t1)
            prim_label, after_wall = self.pack.label[idx], self.pack.after_wall[idx]
        else:
            r_in = r_out = np.zeros((0, w), np.intp)
            c0 = c1 = np.zeros((0, w))
            prim_label, after_wall = np.zeros(0, np.uint8), np.zeros(0, bool)
        labels = np.empty((h, w), np.uint8)
        paint_labels(depth, P[..., 2], r_in, r_out, c0, c1, prim_label, after_wall, anat.wall_m,
                     anat.skin_m + anat.fat_m, anat.skin_m, LABELS["none"], LABELS["soft_tissue"], LABELS["muscle"],
                     LABELS["fat"], LABELS["skin"], ang, labels)
        return labels

    def _shadows_compiled(self, li: np.ndarray, G: np.ndarray, coupled: np.ndarray, shadow_db: float):
        """``_shadows``' float32 arithmetic in one kernel (``twin.ultrasound.kernels.shadows``), bit for bit."""
        from twin.ultrasound.kernels import shadows

        lit = np.empty(li.shape, bool)
        interface_db, att_db, step_db = (np.empty(li.shape, np.float32) for _ in range(3))
        shadows(li, G, float(self.geometry.row_m), self._trans_flat, self._att_per_m, self._opaque_per_m,
                np.ascontiguousarray(coupled), np.float32(shadow_db), interface_db, att_db, step_db, lit)
        return lit, (interface_db, att_db, step_db)

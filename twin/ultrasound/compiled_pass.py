"""The B-mode label pass on the compiled tick (``FORCEU_TICK=compiled``; ``twin.fast``): the sample points, the
labels and interface cosines, and the acoustic shadows of ``twin.ultrasound.simulator.UltrasoundSimulator`` in the
numba kernels of ``twin.ultrasound.kernels``, bit for bit its numpy reference (``_labels_reference``, the numpy
branch of ``_shadows``), which ``FORCEU_TICK=python`` runs (docs/twin.md, "Bit-identical cuts in an episode's CPU");
and the float work before them — the skin crossing, the depth below the skin, the ray intersections — in those of
``twin.ultrasound.ray_kernels``, to float tolerance of the reference (docs/twin.md, "Bit-changing cuts").

``CompiledLabelPass`` is a mixin of ``UltrasoundSimulator``: it reads the simulator's geometry, subject, packed
anatomy and tables.
"""

from __future__ import annotations

import numpy as np

from twin.anatomy.labels import LABELS
from twin.body import TorsoShape
from twin.ultrasound.coupling import coupling_from_gap, face_local


class CompiledLabelPass:
    """The simulator's label pass in kernels (see the module docstring)."""

    def _geometry_setup(self) -> None:
        """The kernels' constants: the skin's parameters (None for a skin model other than ``TorsoShape``, which
        runs the numpy geometry) and each row's exact rows and weight in the interpolation matrix ``_interp``."""
        sh = self.subject.shape
        self._shape_params = None if type(sh) is not TorsoShape else np.array(
            [sh.half_width_m, sh.half_depth_m, sh.centre_height_m, sh.bulge_m, sh.bulge_x_m, sh.bulge_sigma_m])
        self._k_row = np.argmax(self._interp != 0.0, axis=1).astype(np.intp)
        self._k_row = np.minimum(self._k_row, len(self._sub_rows) - 2)
        self._f_row = self._interp[np.arange(len(self._k_row)), self._k_row + 1].copy()
        self._face_local = face_local(self.geometry.angles, self.probe)

    def _candidates_compiled(self, R: np.ndarray, p: np.ndarray, offsets: np.ndarray) -> np.ndarray:
        """``raycast.candidates`` in a kernel (``twin.ultrasound.ray_kernels.candidate_mask``): the primitives that can
        reach the imaging plane's sector, in paint order."""
        from twin.ultrasound.ray_kernels import candidate_mask

        pk, pr = self.pack, self.probe
        mask = np.empty(len(pk.kind), np.bool_)
        candidate_mask(pk.kind, pk.group, pk.Minv, pk.centre, pk.a, pk.b, pk.radius, pk.bound, offsets,
                       np.ascontiguousarray(R), np.ascontiguousarray(p), float(pr.radius_m), float(pr.depth_m),
                       float(pr.half_sector), mask)
        return np.nonzero(mask)[0]

    def _coupling_compiled(self, R: np.ndarray, p: np.ndarray, wall_lift: float, force_n: float | None):
        """``coupling.element_coupling`` with the face points' skin distances in a kernel
        (``twin.ultrasound.ray_kernels.face_gaps``), to float tolerance of the numpy reference."""
        from twin.ultrasound.ray_kernels import face_gaps

        sub = self.subject
        gap = np.empty(len(self.geometry.angles))
        face_gaps(self._face_local, np.ascontiguousarray(R), np.ascontiguousarray(p), self._shape_params,
                  float(wall_lift), gap)
        return coupling_from_gap(gap, self.geometry.angles, self.probe, sub.wall_modulus_pa, force_n, sub.tissue)

    def _geometry_compiled(self, R: np.ndarray, p: np.ndarray, wall_lift: float):
        """``O``, ``U``, ``G``, ``P``, the depth below the skin and the wall's incidence of ``_label_image`` in one
        kernel (``twin.ultrasound.ray_kernels.label_geometry``), to float tolerance of the numpy reference."""
        from twin.ultrasound.ray_kernels import label_geometry

        h, w = self.geometry.size
        O, U, G = np.empty((w, 3)), np.empty((w, 3)), np.empty((h, w))
        P, depth, ang = np.empty((h, w, 3), np.float32), np.empty((h, w)), np.empty((h, w))
        label_geometry(self._face, self._dirs, np.ascontiguousarray(R), np.ascontiguousarray(p), self._shape_params,
                       float(wall_lift), self._depths_col[:, 0], self._decay_col[:, 0], self._sub_rows, self._k_row,
                       self._f_row, O, U, G, P, depth, ang)
        return O, U, G, P, depth, ang

    def _labels_compiled(self, G, P, depth, ang, idx, offsets, O, U) -> np.ndarray:
        """``_labels_reference`` in three kernels: the intersections (``ray_kernels``, to float tolerance), the row
        intervals and the painting (``kernels``, bit for bit from the same intersections)."""
        from twin.ultrasound.kernels import paint_labels, row_intervals
        from twin.ultrasound.ray_kernels import intersect_all

        anat, (h, w) = self.subject.anatomy, self.geometry.size
        if idx.size:
            pk = self.pack
            t0, t1, c0, c1 = (np.empty((idx.size, w)) for _ in range(4))
            intersect_all(pk.kind, pk.group, pk.M, pk.centre, pk.a, pk.b, pk.radius, idx, offsets, O, U, t0, t1, c0, c1)
            r_in, r_out = np.empty(t0.shape, np.intp), np.empty(t0.shape, np.intp)
            row_intervals(G, t0, t1, r_in, r_out)  # numpy's search, bit for bit, sorted stack or not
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

"""The B-mode label pass in numpy, the reference ``FORCEU_TICK=python`` runs and the compiled pass
(``twin.ultrasound.compiled_pass``) is held to: each scan line's crossing of the undeformed skin, the sample points,
the depth below the skin and the wall's incidence, the organ primitives' row intervals painted in order, then the wall
layers by depth (``twin.ultrasound.simulator``'s module docstring, step 3).

``ReferenceLabelPass`` is a mixin of ``UltrasoundSimulator``: it reads the simulator's geometry, subject, packed
anatomy and row tables.
"""

from __future__ import annotations

import numpy as np

from twin.anatomy.labels import LABELS
from twin.ultrasound.raycast import intersect


class ReferenceLabelPass:
    """The simulator's label pass in numpy (see the module docstring)."""

    def _geometry_reference(self, R: np.ndarray, p: np.ndarray, wall_lift: float):
        """``_label_image``'s lines, line parameter, sample points, depth below the skin and wall incidence: numpy."""
        shape, w = self.subject.shape, self.geometry.size[1]
        O = self._face @ R.T + p
        U = self._dirs @ R.T
        t_skin = np.zeros(w)
        for _ in range(3):  # Newton steps to where each line crosses the undeformed skin
            d0, n0 = shape.signed_distance(O + t_skin[:, None] * U, wall_lift)
            step = d0 / np.maximum(-np.sum(n0 * U, axis=1), 0.2)
            t_skin += step
            if np.max(np.abs(step)) < 1e-5:
                break
        G = self._depths_col + t_skin[None, :] * self._decay_col  # (h, w)
        P = (O[None, :, :] + G[..., None] * U[None, :, :]).astype(np.float32)  # (h, w, 3)
        # depth below the skin and incidence on the wall layers: exact on every 4th row, linear in between
        dist, nrm = shape.signed_distance(P[self._sub_rows].reshape(-1, 3), wall_lift)
        n_sub = len(self._sub_rows)
        depth = self._interp @ (-dist.reshape(n_sub, w))
        ang = self._interp @ np.abs(np.einsum("rwi,wi->rw", nrm.reshape(n_sub, w, 3), U))
        return O, U, G, P, depth, ang

    def _labels_reference(self, G, P, depth, ang, idx, offsets, O, U) -> np.ndarray:
        """The labels (and, in ``ang``, the interfaces' incidence cosines) of the candidates ``idx``: numpy."""
        anat, h = self.subject.anatomy, self.geometry.size[0]
        labels = np.where(depth > 0.0, LABELS["soft_tissue"], LABELS["none"]).astype(np.uint8)
        late = []
        if idx.size:
            t0, t1, c0, c1 = intersect(self.pack, idx, offsets, O, U)
            r_in, r_out = self._rows_of(G, t0, t1)  # (k, w) row interval [r_in, r_out) of each primitive
            span = r_out > r_in
            order = np.nonzero(span.any(axis=1))[0]
            for k in order:
                if self.pack.after_wall[idx[k]]:
                    late.append(k)
                else:
                    self._paint(labels, r_in[k], r_out[k], span[k], self.pack.label[idx[k]])
            # incidence of the specular echoes at the entries and exits, in paint order
            kk, jj = np.nonzero(span[order])
            kk = order[kk]
            ang[r_in[kk, jj], jj] = c0[kk, jj]
            ok = r_out[kk, jj] < h
            ang[r_out[kk, jj][ok], jj[ok]] = c1[kk, jj][ok]
        inside = depth > 0.0
        labels[inside & (depth < anat.wall_m)] = LABELS["muscle"]
        labels[inside & (depth < anat.skin_m + anat.fat_m)] = LABELS["fat"]
        labels[inside & (depth < anat.skin_m)] = LABELS["skin"]
        for k in late:
            self._paint(labels, r_in[k], r_out[k], span[k], self.pack.label[idx[k]])
        labels[~inside | (P[..., 2] < 0.0)] = LABELS["none"]
        return labels

    def _rows_of(self, G: np.ndarray, t0: np.ndarray, t1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Row intervals [r_in, r_out) covered by line-parameter intervals [t0, t1] (G grows along each column)."""
        h, w = G.shape
        big = 10.0  # larger than any range of G [m]: makes the column-stacked G one sorted array
        base = np.arange(w) * big
        flat = (G.T + base[:, None]).ravel()
        lo = np.clip(t0, -1.0, 5.0) + base
        hi = np.clip(t1, -1.0, 5.0) + base
        offs = (np.arange(w) * h)[None, :]
        r_in = np.clip(np.searchsorted(flat, lo, side="left") - offs, 0, h)
        r_out = np.clip(np.searchsorted(flat, hi, side="right") - offs, 0, h)
        r_out = np.where(t1 > t0, r_out, r_in)
        return r_in, r_out

    def _paint(self, labels, r_in, r_out, span, label) -> None:
        """Paint one primitive's row intervals on the sub-rectangle of the image it covers."""
        cols = np.nonzero(span)[0]
        j0, j1 = int(cols[0]), int(cols[-1]) + 1
        lo, hi = r_in[j0:j1], r_out[j0:j1]
        r0, r1 = int(lo.min()), int(hi.max())
        rows = self._rows[r0:r1, None]
        labels[r0:r1, j0:j1][(rows >= lo) & (rows < hi)] = label

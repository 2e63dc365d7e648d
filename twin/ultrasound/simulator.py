"""B-mode synthesis: anatomy + probe pose + contact → an 8-bit image in scan-line layout (see geometry.py).

Per frame, for every scan line of the convex array (all lines at once, vectorised):

1. **Coupling** (coupling.py) of each element from the face's penetration into the skin and the contact force.
2. **Tissue compression**: the indentation δ_j of line j (its penetration below the undeformed skin) is taken
   up by the tissue near the face: displayed depth s maps to undeformed distance t(s) = s − δ_j e^(−s/λ) along
   the line (λ = fat + 10 mm), so the skin stays at the face, superficial layers look thinner, deep anatomy is
   unmoved.
3. **Labels**: analytic ray intersections with the organ primitives (raycast.py) painted in order, then the wall
   layers by depth below the same skin (``TorsoShape.signed_distance``), then ribs and sternum.
4. **Echoes**: diffuse backscatter = tissue echogenicity × speckle fixed to the tissue (speckle.py, sampled at
   the undeformed tissue point, moving with its breathing group) + specular echoes at label changes,
   R = ((Z₂ − Z₁)/(Z₂ + Z₁))² × (0.15 + 0.85 cos²) with the analytic incidence angle; a ring-down behind gas.
5. **Propagation**: two-way attenuation (2 α f per cm of tissue path) and interface transmission losses
   (1 − R)² accumulate along the line: bone and gas shadow, fluid enhances.
6. **TGC** compensates the nominal 0.5 dB/cm/MHz plus 80 % of the row-mean excess loss of the lit (not
   shadowed) samples, as the automatic gain optimisation of current scanners does; then a short axial/lateral
   point-spread blur, coupling (uncoupled lines black), log compression over ``dynamic_range_db``.

Deterministic: the same pose, force and time give the identical image.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

import twin.ultrasound.speckle as speckle
from twin.anatomy.labels import LABELS
from twin.anatomy.organs import GROUPS, group_offsets
from twin.breathing import Breathing
from twin.fast import compiled
from twin.probe import DEFAULT_PROBE, ConvexProbe
from twin.ultrasound.compiled_pass import CompiledLabelPass
from twin.ultrasound.coupling import Coupling, element_coupling
from twin.ultrasound.geometry import ImageGeometry
from twin.ultrasound.raycast import PackedAnatomy, candidates
from twin.ultrasound.reference_pass import ReferenceLabelPass
from twin.ultrasound.tissues import TissueTable

SPECULAR_GAIN = 1500.0  # specular echo of R = 1 relative to liver backscatter (fat–muscle R ≈ 0.011 → +12 dB)
NOMINAL_ATTEN = 0.5  # dB/cm/MHz compensated by the TGC
SHADOW_DB = 20.0  # loss in bone, gas and at interfaces beyond which a sample is in acoustic shadow
OPAQUE_ATTEN = 2.0  # dB/cm/MHz: tissues at least this attenuating (bone, cartilage, gas) cast shadows
AUTO_TGC = 0.8  # share of the row-mean excess attenuation the automatic TGC compensates
AUTO_TGC_MAX_DB = 30.0
_MUSCLE = (LABELS["muscle"],)  # the wall (septa parallel to the skin); psoas fibres run along the body
_TABLE = TissueTable()
_LABEL_SHIFT = np.random.default_rng(7).uniform(0, speckle.N_VOXELS, (256, 3)).astype(np.float32)


class UltrasoundFrame:
    """One B-mode frame.

    Attributes:
        bmode: (H, W) uint8 image, rows = depth, columns = scan lines (geometry.py). Formed when first read
            (``UltrasoundSimulator.render``): the labels, coupling and plane quality need only the label pass and
            the shadows, so an episode whose policy never looks at the image does not pay for echoes, blur and
            log compression. The image is the same whenever it is read.
        labels: (H, W) uint8 structures *visible* in the image: tissue label where an echo comes back, 0 in
            uncoupled columns, acoustic shadow and outside the body. The segmentation stand-in.
        anatomy: (H, W) uint8 tissue at every sample of the sector (ground truth, shadows included).
        coupling: (W,) coupling of each scan line in [0, 1].
        coupled_frac: fraction of coupled scan lines.
        indentation_m: depth of the deepest face point below the skin [m].
        contact_force_n: force used for the contact patch [N].
        t_s: time of the frame [s].
    """

    __slots__ = ("_bmode", "_form", "labels", "anatomy", "coupling", "coupled_frac", "indentation_m",
                 "contact_force_n", "t_s")

    def __init__(self, bmode: np.ndarray | None, labels: np.ndarray, anatomy: np.ndarray, coupling: np.ndarray,
                 coupled_frac: float, indentation_m: float, contact_force_n: float, t_s: float,
                 form: Callable[[], np.ndarray] | None = None):
        if bmode is None and form is None:
            raise ValueError("an UltrasoundFrame needs its bmode image or the function that forms it")
        self._bmode, self._form = bmode, form
        self.labels, self.anatomy, self.coupling = labels, anatomy, coupling
        self.coupled_frac, self.indentation_m = coupled_frac, indentation_m
        self.contact_force_n, self.t_s = contact_force_n, t_s

    @property
    def bmode(self) -> np.ndarray:
        """The (H, W) uint8 image (formed at the first read, then kept)."""
        if self._bmode is None:
            self._bmode, self._form = self._form(), None  # the formation's inputs are released with it
        return self._bmode

    @property
    def formed(self) -> bool:
        """Whether the image has been formed (tests and benchmarks)."""
        return self._bmode is not None

    def __getstate__(self):  # a pickled frame carries its image, not the closure that forms it
        return {name: getattr(self, name) for name in ("bmode", *self.__slots__[2:])}

    def __setstate__(self, state):
        self._bmode, self._form = state.pop("bmode"), None
        for name, value in state.items():
            setattr(self, name, value)

    def __repr__(self) -> str:
        h, w = self.labels.shape
        return (f"UltrasoundFrame({h}x{w}, coupled_frac={self.coupled_frac:.2f}, "
                f"contact_force_n={self.contact_force_n:.2f}, t_s={self.t_s:.3f}, formed={self.formed})")


class UltrasoundSimulator(CompiledLabelPass, ReferenceLabelPass):
    """B-mode images of one subject.

    Args:
        subject: a twin.anatomy Subject (its ``shape`` is the skin the contact physics uses).
        probe: the convex probe.
        size: (H, W) = (depth rows, scan lines).
        breathing: the subject's breathing (moves liver, kidneys and the anterior wall).
        gain_db: overall gain; dynamic_range_db: log-compression range.
    """

    def __init__(self, subject, probe: ConvexProbe = DEFAULT_PROBE, size: tuple[int, int] = (128, 128),
                 breathing: Breathing | None = None, gain_db: float = 0.0, dynamic_range_db: float = 55.0):
        self.subject, self.probe = subject, probe
        self.breathing = breathing if breathing is not None else Breathing()
        self.geometry = ImageGeometry(probe, tuple(int(v) for v in size))
        self.pack = PackedAnatomy.from_anatomy(subject.anatomy)
        self.gain_db, self.dynamic_range_db = gain_db, dynamic_range_db
        self._face = self.geometry.face_points()
        self._dirs = self.geometry.directions()
        h, _ = self.geometry.size
        s = self.geometry.depths
        self._depths_col = s[:, None]
        self._rows = np.arange(h)
        self._decay_col = np.exp(-s / (subject.fat_thickness_m + 0.010))[:, None]
        # rows where the skin distance is evaluated exactly, and the linear interpolation matrix to all rows
        self._sub_rows = np.unique(np.append(np.arange(0, h, 4), h - 1))
        self._interp = np.zeros((h, len(self._sub_rows)))
        for i in range(h):
            k = min(int(np.searchsorted(self._sub_rows, i, side="right")) - 1, len(self._sub_rows) - 2)
            r0, r1 = self._sub_rows[k], self._sub_rows[k + 1]
            f = (i - r0) / (r1 - r0)
            self._interp[i, k], self._interp[i, k + 1] = 1.0 - f, f
        f_mhz = probe.centre_frequency_hz * 1e-6
        self._att_per_m = (2.0 * f_mhz * 100.0 * _TABLE.atten).astype(np.float32)  # two-way dB per metre, per label
        self._opaque_per_m = np.float32(2.0 * f_mhz * 100.0 * OPAQUE_ATTEN)
        self._tgc_db = (2.0 * f_mhz * NOMINAL_ATTEN * 100.0 * s)[:, None].astype(np.float32)
        rng = np.random.default_rng([max(subject.id, 0) + 1000 * (subject.id < 0), 0x5EED])
        subject_shift = rng.uniform(0, speckle.N_VOXELS, 3) + 4096 * speckle.N_VOXELS  # keeps coordinates positive
        self._shift = (_LABEL_SHIFT + subject_shift).astype(np.float32)  # speckle offset per label (decorrelates)
        self._grain_per_vox = (_TABLE.grain / speckle.VOXEL_M).astype(np.float32)
        self._volume = speckle.speckle_volume(0)
        # the backscatter's dtype (echogenicity × speckle), which the interface losses were computed in
        self._echo_dtype = np.result_type(_TABLE.echo, self._volume)
        self._textured = _TABLE.texture != 1.0
        self._tex_norm = np.array([math.gamma(1.0 + t) for t in _TABLE.texture], np.float32)
        self._is_muscle = np.isin(np.arange(256), _MUSCLE)
        self._spec_flat = (SPECULAR_GAIN * _TABLE.reflection).astype(np.float32).ravel()
        self._trans_flat = _TABLE.transmission_db.ravel()
        self._floor_db = -30.0 - gain_db
        self._compiled = compiled()  # the label pass in numba kernels (twin.ultrasound.compiled_pass)
        self._geometry_setup()

    # ------------------------------------------------------------------ geometry of one frame
    def _offsets(self, t_s: float) -> np.ndarray:
        off = group_offsets(self.breathing, t_s)
        return np.stack([off[g] for g in GROUPS])

    def _black(self, cp: Coupling, t_s: float) -> UltrasoundFrame:
        h, w = self.geometry.size
        z = np.zeros((h, w), np.uint8)
        return UltrasoundFrame(z, z.copy(), z.copy(), cp.c, cp.fraction, cp.indentation_m, cp.force_n, t_s)

    def _label_image(self, R: np.ndarray, p: np.ndarray, wall_lift: float, offsets: np.ndarray):
        """Undeformed line parameter G, sample points P, depth below the skin, labels, interface cosines."""
        if self._compiled and self._shape_params is not None:
            O, U, G, P, depth, ang = self._geometry_compiled(R, p, wall_lift)
        else:
            O, U, G, P, depth, ang = self._geometry_reference(R, p, wall_lift)
        if self._compiled:
            idx = self._candidates_compiled(R, p, offsets)
        else:
            pr = self.probe
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = R, p
            idx = candidates(self.pack, offsets, T, pr.radius_m, pr.depth_m, pr.half_sector)
        paint = self._labels_compiled if self._compiled else self._labels_reference
        return G, P, depth, paint(G, P, depth, ang, idx, offsets, O, U), ang

    # ------------------------------------------------------------------ rendering
    def render(self, T_torso_probe: np.ndarray, contact_force_n: float | None = None, t_s: float = 0.0,
               scatterers: np.ndarray | None = None) -> UltrasoundFrame:
        """The B-mode frame of the probe at ``T_torso_probe`` (probe_tip in the torso frame).

        Args:
            T_torso_probe: 4x4 pose.
            contact_force_n: measured normal force [N]; None derives it from the indentation and the subject's
                tissue law.
            t_s: time [s] (breathing).
            scatterers: optional (N, 4) point scatterers: torso-frame position [m] and intensity relative to
                liver backscatter (calibration and tests).
        """
        T = np.asarray(T_torso_probe, dtype=float)
        R, p = T[:3, :3], T[:3, 3]
        sub = self.subject
        wall_lift = self.breathing.displacement_m("wall", t_s)
        if self._compiled and self._shape_params is not None:
            cp = self._coupling_compiled(R, p, wall_lift, contact_force_n)
        else:
            cp = element_coupling(self.geometry.angles, self.probe, R, p, sub.shape, wall_lift, sub.wall_modulus_pa,
                                  contact_force_n, sub.tissue)
        if not cp.coupled.any():
            return self._black(cp, t_s)
        offsets = self._offsets(t_s)
        G, P, depth, labels, ang = self._label_image(R, p, wall_lift, offsets)
        li = labels.astype(np.intp)
        lit, losses = self._shadows(li, G, cp.coupled)
        vis_labels = np.where(lit, labels, 0).astype(np.uint8)

        def form() -> np.ndarray:
            return self._form_image(li, G, P, depth, ang, offsets, cp, lit, losses, R, p, scatterers)

        frame = UltrasoundFrame(None, vis_labels, labels, cp.c, cp.fraction, cp.indentation_m, cp.force_n, t_s,
                                form=form)
        if scatterers is not None:  # calibration: form now, the caller's array may change afterwards
            frame.bmode
        return frame

    def _form_image(self, li, G, P, depth, ang, offsets, cp: Coupling, lit, losses, R, p,
                    scatterers: np.ndarray | None) -> np.ndarray:
        """Echoes, TGC, gas ring-down, point-spread blur, coupling and log compression of a labelled frame."""
        tab = _TABLE
        diffuse = self._backscatter(li, P, depth, ang, offsets)
        inten, row_excess, excess = self._gain(diffuse, lit, losses)
        gas_in = np.take(tab.gas, li[1:]) & ~np.take(tab.gas, li[:-1])
        if gas_in.any():  # ring-down behind bowel gas and the lung surface ("dirty" shadow)
            rows, cols = np.nonzero(gas_in)
            step = max(1, int(round(0.003 / self.geometry.row_m)))
            echo = inten[rows + 1, cols]
            for n in range(1, 6):
                r = rows + 1 + n * step
                ok = r < inten.shape[0]
                inten[r[ok], cols[ok]] += echo[ok] * 0.25 ** n
        if scatterers is not None:
            gain = np.power(10.0, (AUTO_TGC * row_excess[:, None] - excess) / 10.0)
            self._add_scatterers(inten, gain, G, R, p, np.atleast_2d(scatterers))
        # point-spread blur (pulse length axially, beam width laterally), coupling, log compression
        blur = inten.copy()
        blur[1:-1] = 0.5 * inten[1:-1] + 0.25 * (inten[:-2] + inten[2:])
        out = blur.copy()
        out[:, 1:-1] = 0.5 * blur[:, 1:-1] + 0.25 * (blur[:, :-2] + blur[:, 2:])
        out *= (cp.c ** 2 * cp.quality).astype(np.float32)[None, :]
        db = np.log10(out + np.float32(1e-12)) * np.float32(10.0 * 255.0 / self.dynamic_range_db)
        bmode = np.clip(db - np.float32(self._floor_db * 255.0 / self.dynamic_range_db), 0, 255).astype(np.uint8)
        bmode[:, ~cp.coupled] = 0
        return bmode

    def _backscatter(self, li: np.ndarray, P: np.ndarray, depth: np.ndarray, ang: np.ndarray,
                     offsets: np.ndarray) -> np.ndarray:
        """Diffuse backscatter (echogenicity × speckle, textures, muscle septa) and the specular echoes."""
        tab = _TABLE
        # diffuse backscatter: echogenicity x speckle at the tissue's own (breathing-compensated) coordinates
        # breathing moves the groups along x only (group_offsets), so only x needs the per-label offset
        k = np.take(self._grain_per_vox, li)
        off_x = offsets[tab.group, 0].astype(np.float32)
        n = speckle.N_VOXELS
        ix = ((P[..., 0] - np.take(off_x, li)) * k + np.take(self._shift[:, 0], li)).astype(np.int64) & (n - 1)
        iy = (P[..., 1] * k + np.take(self._shift[:, 1], li)).astype(np.int64) & (n - 1)
        iz = (P[..., 2] * k + np.take(self._shift[:, 2], li)).astype(np.int64) & (n - 1)
        S = np.take(self._volume, (ix * n + iy) * n + iz)
        textured = np.take(self._textured, li)
        if textured.any():
            S[textured] = np.power(S[textured], np.take(tab.texture, li[textured])) / np.take(self._tex_norm,
                                                                                             li[textured])
        diffuse = np.take(tab.echo, li) * S
        is_muscle = np.take(self._is_muscle, li)
        if is_muscle.any():  # echogenic perimysium septa parallel to the skin
            stri = np.cos(np.pi / 0.0035 * depth[is_muscle]) ** 8
            diffuse[is_muscle] *= (0.4 + 2.5 * stri).astype(np.float32)
        # specular echoes and transmission losses at label changes
        pair = li[:-1] * 256 + li[1:]
        diffuse[1:] += np.take(self._spec_flat, pair) * (0.15 + 0.85 * ang[1:] ** 2).astype(np.float32)
        return diffuse

    def _shadows(self, li: np.ndarray, G: np.ndarray, coupled: np.ndarray):
        """Attenuation, interface losses and acoustic shadows: (lit mask, the per-sample losses the TGC needs)."""
        if self._compiled and self._echo_dtype == np.float32:  # the same float32 arithmetic in one kernel
            return self._shadows_compiled(li, G, coupled, SHADOW_DB)
        pair = li[:-1] * 256 + li[1:]
        interface_db = np.zeros(li.shape, self._echo_dtype)
        interface_db[1:] = np.take(self._trans_flat, pair)
        dG = np.diff(G, axis=0, prepend=G[:1] - self.geometry.row_m).astype(np.float32)
        atten = np.take(self._att_per_m, li)
        att_db = atten * dG
        step_db = att_db + interface_db
        opaque = np.where(atten >= self._opaque_per_m, step_db, interface_db)
        shadow_db = np.cumsum(opaque, axis=0) - interface_db - np.where(atten >= self._opaque_per_m, 0.5 * att_db, 0)
        lit = coupled[None, :] & (shadow_db < SHADOW_DB)
        return lit, (interface_db, att_db, step_db)

    def _gain(self, diffuse: np.ndarray, lit: np.ndarray, losses):
        """The loss along each line and the auto-TGC applied to the backscatter: (intensity, row excess, excess)."""
        interface_db, att_db, step_db = losses
        loss_db = np.cumsum(step_db, axis=0) - interface_db - 0.5 * att_db
        excess = loss_db - self._tgc_db
        row_excess = np.sum(np.where(lit, np.clip(excess, 0.0, AUTO_TGC_MAX_DB), 0.0), axis=1) / np.maximum(
            np.count_nonzero(lit, axis=1), 1)
        inten = diffuse * np.power(np.float32(10.0), (AUTO_TGC * row_excess[:, None] - excess) * np.float32(0.1))
        return inten, row_excess, excess

    def _add_scatterers(self, inten, gain, G, R, p, scat) -> None:
        geo = self.geometry
        h, w = geo.size
        q = (scat[:, :3] - p) @ R
        theta, t_und, y = geo.polar(q)
        col = (theta + self.probe.half_sector) * w / self.probe.sector_rad - 0.5
        rr, cc = np.mgrid[-3:4, -3:4]
        for k in range(len(scat)):
            j = int(np.floor(col[k] + 0.5))
            if not 0 <= j < w or abs(y[k]) > 0.005:
                continue
            s = float(np.interp(t_und[k], G[:, j], geo.depths))  # displayed depth (tissue compression)
            row = s * h / self.probe.depth_m - 0.5
            i = int(np.floor(row + 0.5))
            amp = scat[k, 3] * math.exp(-(y[k] / 0.0015) ** 2)
            ri, ci = i + rr, j + cc
            ok = (ri >= 0) & (ri < h) & (ci >= 0) & (ci < w)
            psf = np.exp(-0.5 * (((ri - row) / 0.6) ** 2 + ((ci - col[k]) / 0.6) ** 2))
            inten[ri[ok], ci[ok]] += amp * psf[ok] * gain[ri[ok], ci[ok]]

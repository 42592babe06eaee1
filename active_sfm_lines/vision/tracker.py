"""Multi-line moving-edges tracker of straight image lines, after ViSP's vpMeLine / vpMeTracker.

Each tracked line (:class:`MovingEdgeLine`) is a segment sampled by *sites* every
``sample_step`` pixels (Bouthemy's moving edges as used by Marchand et al.). Per frame:

1. The segment is predicted from the line's recent motion (constant velocity of each end
   along the normal).
2. Every site is searched along the normal (:mod:`.edges`) with the line's own edge model
   (step edge of either polarity, or thin bar), chosen at initialisation. A site matches only
   if its contrast passes the threshold, lies within [min_ratio, max_ratio] of *that site's*
   contrast in the previous frame (ViSP's mu1/mu2 likelihood test) and the local image edge is
   oriented like the line; ``extremity_sites`` extra sites beyond each end are tested against
   the line's median contrast (ViSP's extremity seeking, here with the same tests).
3. A straight line is fitted to the matched sites by IRLS with Tukey's biweight; sites of low
   weight are M-estimator rejects (ViSP: weight < 0.2). The segment keeps the longest run of
   inliers without a gap of more than ``max_gap_sites`` sites, so ends retract where the edge
   stops and grow by at most ``extremity_sites`` sites per end and frame where it continues;
   the sites are re-sampled uniformly on the new segment for the next frame.
4. The line's quality is the *good-site ratio* (inliers / expected sites inside the image).
   Below ``min_good_ratio`` the frame is weak: the line is not reported, and after more than
   ``weak_frames`` weak frames in a row (or at once with fewer than ``min_sites`` inliers or a
   segment shorter than ``min_length``) it is lost.

:class:`LineTracker` runs the lines, resolves two tracks collapsing on one line, re-acquires
lost ones (a moving-edges probe at the predicted position, then LSD candidates) under their old
id only when the candidate is consistent with the predicted line (gate growing with the
frames lost, capped) and, while fewer than ``n_lines`` tracks are valid, re-detects new lines
with LSD on one tile of the image every ``redetect_interval`` frames (a budget: at most one
tile's LSD per such frame, at the coarse ``redetect_scale``); new tracks get new ids and are
reported after ``confirm_frames`` good frames. Ids are never reused.

Geometry (:mod:`.camera`). The line model lives in *undistorted* pixel coordinates (straight
lines stay straight); sites are mapped through the plumb_bob distortion to the raw image to be
searched along the local (distorted) normal, and found points are undistorted before fitting.
The output normal h is the unit normal of the interpretation plane in the camera optical frame
(REP-103), h = normalize(K^T l) for the undistorted pixel line l, with a sign kept continuous
per track.

Only the lines themselves are iterated in Python. No rclpy.
"""

from dataclasses import dataclass, field
import math

import numpy as np

from .camera import Camera, check_image
from .detect import SegmentDetector
from .edges import EdgeSearch, GOOD, M_ESTIMATOR, OUTSIDE
from .fit import _med, irls_line, plane_normal

PROFILES = ('auto', 'edge', 'bar')


@dataclass
class TrackerParams:
    """Tuning of the moving-edges tracker (lengths in pixels, contrasts in grey levels).

    Attributes:
        sample_step: spacing of the sites along the segment (ViSP's sample step).
        search_range: sites search +-search_range integer steps along the normal (ViSP's
            range); a line not found there is searched once more with twice the range.
        profile: edge model of the lines: 'auto' (chosen per line at initialisation: step edge
            of either polarity, or thin bar), 'edge' (step edges only) or 'bar' (bars only).
        bar_width: expected bar width ('bar' model).
        edge_half_length: taps on each side of the step ('edge' model).
        mask_width: taps averaged along the line direction (odd); >= 3 enables the
            orientation test.
        threshold: minimum contrast of a site (ViSP's likelihood threshold, grey levels).
        two_sided: 'bar' model: require the threshold on *each* flank, so that step edges
            (e.g. occluder borders) do not pass as bars.
        min_ratio, max_ratio: accepted range of a candidate's contrast relative to the
            contrast found at that site in the previous frame (ViSP's 1 - mu1, 1 + mu2).
        max_site_angle: a site's local image edge may deviate at most this much (rad) from
            the line (0 disables the test).
        irls_iterations: IRLS iterations of the robust line fit.
        tukey_c: Tukey biweight constant, in units of the robust (MAD) residual scale.
        min_scale: floor of the robust scale, so that sub-pixel noise does not reject inliers.
        inlier_weight: sites of lower final Tukey weight are M-estimator rejects.
        extremity_sites: candidate sites tried beyond each end per frame (extremity seeking;
            also the bound on growth per frame, in sites).
        max_gap_sites, max_gap_fraction: a run of more failed sites than max_gap_sites and
            than this fraction of the sites splits the segment (the part with most inliers is
            kept): ends retract where the edge stops, a crossing line does not cut it.
        offset_penalty: a site's candidates are ranked by contrast minus this many grey levels
            per px of distance to the predicted position.
        min_sites: a line with fewer inlier sites is lost at once.
        min_good_ratio: good-site ratio below which a frame is weak (line not reported).
        max_scale: a frame whose inliers scatter more than this (robust scale, px) about the
            fitted line is weak too (a curved or textured edge is not a straight line).
        weak_frames: a line weak for more consecutive frames than this is lost.
        min_length: a line shorter than this is lost.
        predict: predict each line from its recent motion.
        detect_min_length: LSD segments shorter than this are not candidates of new lines.
        detect_candidates: LSD segments tried per missing line (initialisation and
            re-detection), longest first.
        init_min_good_ratio: good-site ratio a candidate needs after locking to become a track.
        refine_iterations: tracking passes on the detection frame to lock a new line.
        refine_extremity_sites: extremity-seeking sites per end and pass while locking.
        duplicate_angle, duplicate_distance: two lines closer than this (rad, px) are the same.
        redetect_interval: while fewer than n_lines tracks are valid, LSD runs on one tile of
            the image every this many frames (0: never).
        redetect_tiles: the image is cut into this many overlapping tiles (1, 2, 4, 6 or 9),
            visited in turn.
        redetect_scale, redetect_quant: LSD's image scale and gradient quantization bound for
            re-detection (initialisation uses OpenCV's 0.8 and 2.0): the coarser pyramid level
            costs 0.4x as much per tile and still finds the long edges that become tracks
            (locked by moving edges at full resolution); the higher bound (gradients below
            10.5 grey levels per px ignored) keeps the weak blurred texture that the coarse
            level also finds out of the candidates.
        redetect_family: 'same': re-detected lines keep to the model family (edge or bar) most
            of the initial lines chose (with profile 'auto'); 'any': no restriction.
        confirm_frames: a re-detected line is reported after this many good frames.
        reacquire_distance, reacquire_angle: gate (px, rad) between a lost track's predicted
            line and a candidate for it to take the old id back...
        reacquire_growth, reacquire_angle_growth: ...growing by this much per lost frame...
        reacquire_max_distance, reacquire_max_angle: ...up to these caps.
        reacquire_probe_frames: a lost track is probed with moving edges at its predicted
            position during this many frames.
        max_lost_frames: a track lost longer than this is forgotten (its id is never reused).
    """

    sample_step: float = 5.0
    search_range: int = 8
    profile: str = 'auto'
    bar_width: float = 3.0
    edge_half_length: int = 3
    mask_width: int = 3
    threshold: float = 15.0
    two_sided: bool = True
    min_ratio: float = 0.5
    max_ratio: float = 1.5
    max_site_angle: float = math.radians(30.0)
    irls_iterations: int = 4
    tukey_c: float = 4.685
    min_scale: float = 0.2
    inlier_weight: float = 0.2
    extremity_sites: int = 3
    max_gap_sites: int = 3
    max_gap_fraction: float = 0.2
    offset_penalty: float = 2.0
    min_sites: int = 8
    min_good_ratio: float = 0.65
    max_scale: float = 1.0
    weak_frames: int = 2
    min_length: float = 20.0
    predict: bool = True
    detect_min_length: float = 30.0
    detect_candidates: int = 4
    init_min_good_ratio: float = 0.7
    refine_iterations: int = 3
    refine_extremity_sites: int = 6
    duplicate_angle: float = math.radians(3.0)
    duplicate_distance: float = 4.0
    redetect_interval: int = 2
    redetect_tiles: int = 9
    redetect_scale: float = 0.5
    redetect_quant: float = 4.0
    redetect_family: str = 'same'
    confirm_frames: int = 2
    reacquire_distance: float = 6.0
    reacquire_angle: float = math.radians(4.0)
    reacquire_growth: float = 1.0
    reacquire_angle_growth: float = math.radians(0.25)
    reacquire_max_distance: float = 20.0
    reacquire_max_angle: float = math.radians(8.0)
    reacquire_probe_frames: int = 30
    max_lost_frames: int = 90

    def __post_init__(self):
        """Reject values that would make the tracker meaningless."""
        if self.profile not in PROFILES:
            raise ValueError(f"profile must be 'bar' or 'edge' (or 'auto': chosen per line), "
                             f'got {self.profile!r}')
        if self.sample_step <= 0 or self.search_range < 1 or self.mask_width < 1:
            raise ValueError('sample_step must be > 0, search_range and mask_width >= 1')
        if self.mask_width % 2 == 0:
            raise ValueError('mask_width must be odd')
        if not 0 < self.min_ratio <= 1 <= self.max_ratio:
            raise ValueError('need 0 < min_ratio <= 1 <= max_ratio')
        if self.min_sites < 2 or self.irls_iterations < 1:
            raise ValueError('min_sites must be >= 2, irls_iterations >= 1')
        if self.extremity_sites < 0 or self.max_gap_sites < 0 or self.weak_frames < 0:
            raise ValueError('extremity_sites, max_gap_sites and weak_frames must be >= 0')
        if not 0 <= self.min_good_ratio <= 1 or not 0 <= self.init_min_good_ratio <= 1:
            raise ValueError('min_good_ratio and init_min_good_ratio must be in [0, 1]')
        if self.redetect_tiles not in _TILE_GRIDS:
            raise ValueError('redetect_tiles must be one of '
                             f'{", ".join(map(str, TILE_CHOICES))}; got {self.redetect_tiles!r}')
        if not 0 < self.redetect_scale <= 1 or not self.redetect_quant > 0:
            raise ValueError('redetect_scale must be in (0, 1], redetect_quant > 0')
        if self.redetect_family not in ('same', 'any'):
            raise ValueError("redetect_family must be 'same' or 'any'")
        if self.redetect_interval < 0 or self.confirm_frames < 0:
            raise ValueError('redetect_interval and confirm_frames must be >= 0')


_TILE_GRIDS = {1: (1, 1), 2: (2, 1), 4: (2, 2), 6: (3, 2), 9: (3, 3)}
#: the values ``redetect_tiles`` may take (tiles: grids 1x1, 2x1, 2x2, 3x2, 3x3)
TILE_CHOICES = tuple(sorted(_TILE_GRIDS))


def _runs(a):
    """(start, stop) of the runs of True in a bool array."""
    x = np.concatenate([[False], a, [False]])
    d = np.flatnonzero(x[1:] != x[:-1])
    return d[::2], d[1::2]


def _best_cluster(inl, max_gap):
    """Index range [lo, hi] of the cluster of inliers with most inliers.

    Inliers separated by at most ``max_gap`` failed sites belong to one cluster.
    """
    idx = np.flatnonzero(inl)
    if idx.size == 0:
        return None
    cut = np.flatnonzero(np.diff(idx) > max_gap + 1)
    starts = np.concatenate([[0], cut + 1])
    stops = np.concatenate([cut, [idx.size - 1]])
    k = int(np.argmax(stops - starts))
    return int(idx[starts[k]]), int(idx[stops[k]])


class MovingEdgeLine:
    """One tracked straight line (moving-edges sites on a segment).

    The segment is held in undistorted pixel coordinates (``p0``, ``p1``); ``endpoints_px``
    gives it in the raw image. ``h`` is the interpretation-plane normal (sign continuous).
    ``family`` ('edge' or 'bar') and ``polarity`` (+1/-1) are its edge model.
    """

    def __init__(self, p0_px, p1_px, camera, params=None, polarity=1, track_id=-1, edges=None,
                 family=None, wide=None):
        """Start a line on the raw-image segment p0_px -> p1_px (not yet locked to the image).

        ``camera`` is a :class:`~.camera.Camera` or a 3x3 K (no distortion); ``edges`` (and
        ``wide``, twice the range) the :class:`~.edges.EdgeSearch` of ``params`` to share
        (None = build them); ``family`` None = from ``params.profile`` ('edge' for 'auto').
        """
        self.cam = camera if isinstance(camera, Camera) else Camera(camera)
        self.p = params or TrackerParams()
        self.edges = edges or EdgeSearch(self.p)
        self._wide = wide
        ends = self.cam.undistort(np.array([p0_px, p1_px], float).reshape(2, 2))
        self.p0, self.p1 = ends[0].copy(), ends[1].copy()
        if np.linalg.norm(self.p1 - self.p0) < 1e-6:
            raise ValueError('segment endpoints coincide')
        self.family = family or ('bar' if self.p.profile == 'bar' else 'edge')
        self.polarity = 1.0 if polarity >= 0 else -1.0
        self.id = int(track_id)
        self.h = None
        self.lost = False
        self.frames_lost = 0
        self.weak = 0              # consecutive weak frames
        self.good_frames = 0       # frames reported since the start (or re-acquisition)
        self.confirmed = True
        self.n_sites = 0
        self.good_ratio = 0.0
        self.scale = 0.0           # robust residual scale of the inliers (px)
        self.sites_px = np.zeros((0, 2))
        self.site_states = np.zeros(0, np.int8)
        self.site_px_all = np.zeros((0, 2))
        self.mean_contrast = 0.0
        self.motion = 0.0
        self.v0 = np.zeros(2)      # per-frame displacement of each end along the normal
        self.v1 = np.zeros(2)
        self._ref_t = None     # previous inlier positions along the segment (from p0)
        self._ref_c = None     # ... and their contrasts, for the likelihood-ratio test

    # -- properties

    @property
    def endpoints_undistorted(self):
        """(2, 2) segment ends in undistorted pixel coordinates."""
        return np.array([self.p0, self.p1])

    @property
    def endpoints_px(self):
        """(2, 2) segment ends in raw image pixel coordinates."""
        return self.cam.distort(self.endpoints_undistorted)

    @property
    def direction(self):
        """Unit direction p0 -> p1 (undistorted pixels)."""
        d = self.p1 - self.p0
        return d / math.sqrt(d @ d)

    @property
    def length(self):
        """Segment length in undistorted pixels."""
        d = self.p1 - self.p0
        return math.sqrt(d @ d)

    @property
    def valid(self):
        """Reported this frame: tracked, not weak, confirmed."""
        return not self.lost and self.weak == 0 and self.confirmed

    def predicted(self, frames=1):
        """(p0, p1) predicted ``frames`` ahead from the ends' recent normal motion."""
        if not self.p.predict:
            return self.p0.copy(), self.p1.copy()
        k = float(min(frames, 5))
        return self.p0 + k * self.v0, self.p1 + k * self.v1

    def _wide_search(self):
        if self._wide is None:
            from dataclasses import replace
            self._wide = EdgeSearch(replace(self.p, search_range=2 * self.p.search_range))
        return self._wide

    # -- tracking

    def track(self, image, use_ratio=True, n_ext=None, check=True, wide=False, commit=True):
        """Track the line into ``image`` (uint8 mono). Return True if it is still tracked.

        ``use_ratio`` = False skips the likelihood-ratio test against the previous frame (the
        extremity sites are still tested against the line's median contrast once known);
        ``n_ext`` sets the number of extremity-seeking sites per end (default
        ``extremity_sites``); ``wide`` searches twice the range. With ``commit`` False a lost
        result leaves the line unchanged (used for retries).
        """
        if check:
            check_image(image)
        sites = self._sites(use_ratio, n_ext)
        if sites is None:
            return self._lose(commit)
        q, n, cref = sites[:3]
        search = self._wide_search() if wide else self.edges
        hit = search.search(image, q, n, self.cam, self.family, self.polarity, cref)
        return self._finish(sites, hit, commit)

    def _sites(self, use_ratio=True, n_ext=None):
        """Sites of this frame: (q (N, 2), n (2,), cref (N,) or None, s, a0, d, E, n_int).

        None if the predicted segment is degenerate.
        """
        p = self.p
        E = p.extremity_sites if n_ext is None else int(n_ext)
        a0, a1 = self.predicted() if self.h is not None else (self.p0, self.p1)
        dv = a1 - a0
        L = math.sqrt(dv @ dv)
        if L < 1e-6:
            return None
        d = dv / L
        n = np.array([-d[1], d[0]])
        n_int = max(int(math.ceil(L / p.sample_step)), 1)
        step = L / n_int
        # site positions along the segment (from a0): E beyond each end, n_int+1 inside
        s = np.arange(-E, n_int + 1 + E, dtype=np.float64)
        s *= step
        s[:E] = -p.sample_step * np.arange(E, 0, -1)
        s[n_int + 1 + E:] = L + p.sample_step * np.arange(1, E + 1)
        q = a0 + s[:, None] * d
        cref = None
        if self.mean_contrast > 0:
            cref = np.full(len(s), self.mean_contrast, np.float32)
            if use_ratio and self._ref_c is not None and self._ref_c.size:
                interior = slice(E, n_int + 1 + E)
                cref[interior] = np.interp(s[interior], self._ref_t, self._ref_c)
            elif not use_ratio:
                cref[E:n_int + 1 + E] = np.nan
        return q, n, cref, s, a0, d, E, n_int

    def _finish(self, sites, hit, commit=True):
        """Fit, extremities, quality and state from the searched sites (see :meth:`track`)."""
        p, cam = self.p, self.cam
        q, n, cref, s, a0, d, E, n_int = sites
        state, found, X, rc = hit
        good = state == GOOD
        gidx = np.flatnonzero(good)
        if gidx.size < max(p.min_sites, 2):
            return self._lose(commit)
        Xg = X[gidx]
        fit = irls_line(Xg, (Xg - a0) @ n, p.irls_iterations, p.tukey_c, p.min_scale)
        if fit is None:
            return self._lose(commit)
        m, dn, nn, w = fit
        if dn @ d < 0:     # keep p0 -> p1 orientation, hence the normal and polarity
            dn, nn = -dn, -nn
        inl = np.zeros(len(s), bool)
        inl[gidx] = w >= p.inlier_weight
        # extremity seeking / retraction: the biggest cluster of inliers without a long gap,
        # extending into the extremity sites only through contiguous inliers
        inside_int = state[E:n_int + 1 + E] != OUTSIDE
        cl = _best_cluster(inl, max(p.max_gap_sites, int(p.max_gap_fraction * len(s))))
        if cl is None:
            return self._lose(commit)
        lo, hi = cl
        pick = np.zeros(len(s), bool)
        pick[lo:hi + 1] = inl[lo:hi + 1]
        n_pick = int(pick.sum())
        n_int_pick = int(pick[E:n_int + 1 + E].sum())
        expected = max(int(inside_int.sum()), 1)
        good_ratio = min(n_int_pick / expected, 1.0)
        if n_pick < p.min_sites:
            return self._lose(commit)
        Xp = X[pick]
        t = (Xp - m) @ dn
        t0, t1 = float(t.min()), float(t.max())
        if t1 - t0 < p.min_length:
            return self._lose(commit)
        new0, new1 = m + t0 * dn, m + t1 * dn
        prev0, prev1 = self.p0, self.p1
        old_n = self.normal
        prev_mid = 0.5 * (prev0 + prev1)
        # normal motion of each end (for the prediction): new end vs the previous line
        if self.h is not None:
            nx, ny = float(old_n[0]), float(old_n[1])
            v0 = float((new0[0] - prev0[0]) * nx + (new0[1] - prev0[1]) * ny) * old_n
            v1 = float((new1[0] - prev1[0]) * nx + (new1[1] - prev1[1]) * ny) * old_n
            self.v0 = 0.5 * (self.v0 + v0) if self.good_frames else v0
            self.v1 = 0.5 * (self.v1 + v1) if self.good_frames else v1
        self.p0, self.p1 = new0, new1
        # how far the line jumped this frame: decides which of two colliding tracks is genuine
        self.motion = abs(float((prev_mid - m) @ nn))
        # --- state for the next frame
        order = np.argsort(t)
        self._ref_t = (t - t0)[order]
        self._ref_c = rc[pick][order]
        self.mean_contrast = _med(self._ref_c)
        self.sites_px = found[pick][order]
        st = state.copy()
        st[good & ~pick] = M_ESTIMATOR            # or outside the kept cluster
        self.site_states = st
        self.site_px_all = found
        self.n_sites = n_pick
        self.good_ratio = good_ratio
        r = (Xp - m) @ nn
        self.scale = 1.4826 * _med(np.abs(r))
        wp = np.maximum(w[np.searchsorted(gidx, np.flatnonzero(pick))], 1e-3)[order]
        h = plane_normal(cam.normalized(Xp[order]), wp)
        if self.h is not None and h @ self.h < 0:
            h = -h
        self.h = h
        self.lost = False
        self.frames_lost = 0
        if good_ratio < p.min_good_ratio or self.scale > p.max_scale:
            self.weak += 1
            if self.weak > p.weak_frames:
                return self._lose(True)
        else:
            self.weak = 0
            self.good_frames += 1
            if not self.confirmed and self.good_frames >= p.confirm_frames:
                self.confirmed = True
        return True

    @property
    def normal(self):
        """Unit normal of the segment (undistorted pixels), (-d_y, d_x)."""
        d = self.direction
        return np.array([-d[1], d[0]])

    def _lose(self, commit=True):
        if commit:
            self.lost = True
            self.n_sites = 0
            self.weak = 0
        return False

    def refine(self, image, iterations=None):
        """Lock a freshly placed segment onto the image (first pass without contrast history)."""
        ok = False
        for k in range(iterations or self.p.refine_iterations):
            # first pass: lock and learn the contrast; then extend against it
            ok = self.track(image, use_ratio=k > 0,
                            n_ext=self.p.refine_extremity_sites if k else 0)
            if not ok:
                return False
        self.weak = 0
        return ok

    def same_line(self, other):
        """Tell whether ``other`` (a MovingEdgeLine) lies on nearly the same, overlapping line."""
        return _same_line(self.p0, self.p1, other.p0, other.p1, self.p.duplicate_angle,
                          self.p.duplicate_distance)

    def quality(self):
        """Per-line quality: good-site ratio, inliers, residual scale (px), contrast, length."""
        return {'good_ratio': round(self.good_ratio, 3), 'sites': int(self.n_sites),
                'scale_px': round(self.scale, 3), 'contrast': round(self.mean_contrast, 1),
                'length_px': round(self.length, 1), 'model': self.model}

    @property
    def model(self):
        """Edge model as text: 'edge+', 'edge-', 'bar+' or 'bar-'."""
        return self.family + ('+' if self.polarity > 0 else '-')


def _line_angle(d1, d2):
    return math.acos(min(abs(float(d1 @ d2)), 1.0))


def _same_line(a0, a1, b0, b1, max_angle, max_dist):
    """Two undistorted segments are the same line: parallel, close, overlapping."""
    ax, ay = float(a0[0]), float(a0[1])
    ux, uy = float(a1[0]) - ax, float(a1[1]) - ay
    vx, vy = float(b1[0]) - float(b0[0]), float(b1[1]) - float(b0[1])
    la, lb = math.hypot(ux, uy), math.hypot(vx, vy)
    if la < 1e-12 or lb < 1e-12:
        return False
    ux, uy = ux / la, uy / la
    if math.acos(min(abs(ux * vx + uy * vy) / lb, 1.0)) > max_angle:
        return False
    mx = 0.5 * (float(b0[0]) + float(b1[0])) - ax
    my = 0.5 * (float(b0[1]) + float(b1[1])) - ay
    if abs(mx * -uy + my * ux) > max_dist:
        return False
    t0 = (float(b0[0]) - ax) * ux + (float(b0[1]) - ay) * uy
    t1 = (float(b1[0]) - ax) * ux + (float(b1[1]) - ay) * uy
    return min(la, max(t0, t1)) > max(0.0, min(t0, t1))


def _line_gap(a0, a1, b0, b1):
    """(angle, distance of b's ends to line a (max), overlap along a) of two segments."""
    da = (a1 - a0) / np.linalg.norm(a1 - a0)
    db = (b1 - b0) / np.linalg.norm(b1 - b0)
    na = np.array([-da[1], da[0]])
    dist = max(abs(float((b0 - a0) @ na)), abs(float((b1 - a0) @ na)))
    ta = sorted([0.0, float((a1 - a0) @ da)])
    tb = sorted([float((b0 - a0) @ da), float((b1 - a0) @ da)])
    return _line_angle(da, db), dist, min(ta[1], tb[1]) - max(ta[0], tb[0])


# ----------------------------------------------------------------------------- several lines

@dataclass
class TrackFrame:
    """Tracker output for one frame (only lines reported in this frame).

    Attributes:
        ids: (M,) persistent track ids.
        endpoints: (M, 2, 2) segment ends in raw image pixels.
        normals: (M, 3) unit interpretation-plane normals h (camera optical frame).
        n_sites: (M,) inlier sites per line.
        quality: (M,) good-site ratio of each line (inliers / expected sites).
        lost_ids: ids currently lost (awaiting re-acquisition).
        reacquired_ids: ids re-acquired in this frame.
        new_ids: ids created in this frame (initialisation or re-detection).
    """

    ids: np.ndarray
    endpoints: np.ndarray
    normals: np.ndarray
    n_sites: np.ndarray
    quality: np.ndarray = field(default_factory=lambda: np.zeros(0))
    lost_ids: list = field(default_factory=list)
    reacquired_ids: list = field(default_factory=list)
    new_ids: list = field(default_factory=list)


class LineTracker:
    """Tracks several lines with persistent ids; re-acquires lost ones, re-detects new ones."""

    def __init__(self, K, D=None, params=None, image_size=None, first_id=0):
        """Set the camera (K 3x3, plumb_bob D) and parameters; image_size = (w, h) optional.

        Without ``image_size`` the first image sets it. Ids start at ``first_id``. See
        :class:`~.camera.Camera` for the checks (ValueError).
        """
        self.cam = Camera(K, D, image_size)
        self.params = params or TrackerParams()
        self.edges = EdgeSearch(self.params)
        self._wide = None
        self.detector = SegmentDetector()
        self.redetector = SegmentDetector(self.params.redetect_scale, self.params.redetect_quant)
        self.shape = None if self.cam.size is None else self.cam.size[::-1]    # (h, w)
        self.lines = {}          # id -> MovingEdgeLine (tracked or lost)
        self.n_lines = 0
        self.family = None       # the model family of re-detected lines ('same'), or None
        self.endpoint_mode = False
        self._pending = {}       # id -> endpoint pair not locked yet (retried every frame)
        self._next_id = int(first_id)
        self._frame = 0
        self._tile = 0
        self._new = []
        self.stats = {'redetections': 0, 'reacquisitions': 0, 'new_tracks': 0}

    @property
    def pending(self):
        """Ids of endpoint pairs not locked yet (retried every frame)."""
        return list(self._pending)

    @property
    def next_id(self):
        """The id the next new track will get (ids are never reused)."""
        return self._next_id

    # -- helpers

    def _check(self, image):
        check_image(image, self.shape)
        if self.shape is None:
            self.cam.check_size(image.shape[::-1])
            self.shape = image.shape

    def _wide_search(self):
        if self._wide is None:
            from dataclasses import replace
            self._wide = EdgeSearch(replace(self.params,
                                            search_range=2 * self.params.search_range))
        return self._wide

    def _new_line(self, seg, family, polarity, track_id=-1):
        return MovingEdgeLine(seg[:2], seg[2:], self.cam, self.params, polarity, track_id,
                              self.edges, family, self._wide_search())

    def _models(self, image, seg, family=None):
        """Edge models (family, polarity) to try on a raw segment, most likely first.

        One response evaluation per family on sites along the segment: the polarity is the
        sign of the median strongest response within +-2 px; a bar is tried only if both its
        flanks pass the threshold on most sites (a step edge fails that).
        """
        p = self.params
        fams = [family] if family else (['bar'] if p.profile == 'bar' else
                                        ['edge'] if p.profile == 'edge' else ['bar', 'edge'])
        a, b = self.cam.undistort(np.asarray(seg, float).reshape(2, 2))
        L = float(np.linalg.norm(b - a))
        if L < 1e-6:
            return []
        d = (b - a) / L
        n = np.array([-d[1], d[0]])
        k = max(int(L / p.sample_step), 2)
        q = a + np.linspace(0.1, 0.9, k)[:, None] * (b - a)
        R = self.edges.R
        out = []
        for fam in fams:
            resp, side, _, inside, _, _ = self.edges.responses(image, q, n, self.cam, fam)
            if inside.sum() < 2:
                continue
            near = resp[inside, R - 1:R + 4]           # offsets -2..2
            if fam == 'bar' and side is not None:
                sd = side[inside, R - 2:R + 3]
                pos = np.median((near - sd).max(1))
                neg = np.median((-near - sd).max(1))
                strength, pol = max((pos, 1), (neg, -1))
                if strength >= p.threshold:
                    out.append((strength, fam, pol))
            else:
                j = np.abs(near).argmax(1)
                v = near[np.arange(len(near)), j]
                pol = 1 if np.median(v) >= 0 else -1
                strength = float(np.median(pol * v))
                if strength >= p.threshold:
                    out.append((strength, fam, pol))
        # a bar that passes its two-sided test is a bar (its flanks would also pass as steps)
        out.sort(key=lambda x: (x[1] != 'bar', -x[0]))
        return [(f, s) for _, f, s in out]

    def _lock(self, image, seg, family=None, polarity=None, track_id=-1, min_ratio=None):
        """Refine a raw segment (x0 y0 x1 y1) into a line, or None if it does not lock.

        The model is ``family``/``polarity`` if given, else chosen by :meth:`_models`. A
        segment restricted to step edges (re-detection, ``redetect_family`` 'same') that passes
        the two-sided bar test is a thin bar all the same and is locked as one: one of its
        flanks tracked as a step edge would lie half the bar's width off the line (2 px for a
        4 px bar, up to 14 mrad of h measured on the phantom scenes).
        """
        p = self.params
        if polarity is None and family == 'edge' and p.profile == 'auto':
            models = self._models(image, seg)
            if not models or models[0][0] != 'bar':
                models = [m for m in models if m[0] == 'edge']
        else:
            models = ([(family, polarity)] if polarity is not None
                      else self._models(image, seg, family))
        need = p.init_min_good_ratio if min_ratio is None else min_ratio
        for fam, pol in models[:1] if polarity is None else models:
            try:
                ln = self._new_line(np.asarray(seg, float).ravel(), fam, pol, track_id)
            except ValueError:
                return None
            if ln.refine(image) and ln.good_ratio >= need and ln.scale <= p.max_scale:
                return ln
        return None

    def _duplicate(self, line, exclude=None):
        return any(o is not line and o.id != exclude and not o.lost and line.same_line(o)
                   for o in self.lines.values())

    def _on_active_line(self, a, b, exclude=None):
        p = self.params
        return any(o.id != exclude and not o.lost
                   and _same_line(o.p0, o.p1, a, b, p.reacquire_max_angle, p.duplicate_distance)
                   for o in self.lines.values())

    def _add(self, line, confirmed=True):
        line.id = self._next_id
        self._next_id += 1
        line.confirmed = confirmed
        line.good_frames = 0
        self.lines[line.id] = line
        self._new.append(line.id)
        self.stats['new_tracks'] += 1
        return line.id

    def _set_family(self):
        if self.params.profile != 'auto' or self.params.redetect_family != 'same':
            return
        fams = [ln.family for ln in self.lines.values()]
        if fams:
            self.family = max(('bar', 'edge'), key=fams.count)

    # -- public API

    def initialize(self, image, n_lines=3, endpoints=None):
        """Start tracks on ``image``; return their ids.

        Without ``endpoints``: LSD segments of at least ``detect_min_length``, longest first
        (``detect_candidates`` per line), are locked with the edge model each one shows, and
        the ``n_lines`` best distinct ones (by supported length, i.e. length times good-site
        ratio) become tracks; texture that does not lock as a straight edge with a good-site
        ratio of ``init_min_good_ratio`` is rejected. Later frames re-detect while fewer than
        ``n_lines`` are valid.

        With ``endpoints`` = (M, 2, 2) approximate raw-pixel end pairs, id ``first_id + i`` is
        the i-th pair: the LSD segment nearest to each pair (the pair itself if none is near)
        is locked; a pair that does not lock is retried on the following frames under its id
        (and the ids returned are those locked now). No new lines are re-detected then.
        """
        self._check(image)
        p = self.params
        self.n_lines = int(n_lines)
        segs = self.detector.detect(image, min_length=min(p.detect_min_length,
                                                          p.min_length))
        self._new = []
        if endpoints is None:
            locked = []
            for seg in segs[:p.detect_candidates * max(n_lines, 1)]:
                if np.hypot(seg[2] - seg[0], seg[3] - seg[1]) < p.detect_min_length:
                    continue
                if any(_same_line(o.p0, o.p1, *self.cam.undistort(seg.reshape(2, 2)
                                                                  .astype(float)),
                                  p.duplicate_angle, p.duplicate_distance) for o in locked):
                    continue
                ln = self._lock(image, seg)
                if ln is not None:
                    locked.append(ln)
            locked.sort(key=lambda ln: -ln.length * ln.good_ratio)
            ids = []
            for ln in locked:
                if len(ids) >= n_lines:
                    break
                if not self._duplicate(ln):
                    ids.append(self._add(ln))
            self._set_family()
            return ids
        ends = np.asarray(endpoints, dtype=float)
        if ends.ndim != 3 or ends.shape[1:] != (2, 2):
            raise ValueError(f'endpoints must have shape (M, 2, 2), got {ends.shape}')
        self.endpoint_mode = True
        self.n_lines = len(ends)
        und = (self.cam.undistort(segs.reshape(-1, 2).astype(float)).reshape(-1, 4)
               if len(segs) else segs)
        ids = []
        for pair in ends:                             # loop over requested lines
            tid = self._next_id
            self._next_id += 1
            ln = self._lock_pair(image, pair, und, segs, tid)
            if ln is None:
                self._pending[tid] = pair
                continue
            self.lines[tid] = ln
            self._new.append(tid)
            ids.append(tid)
        return ids

    def _lock_pair(self, image, pair, und, segs, tid):
        """Lock the line nearest to an endpoint pair (LSD segment, else the pair itself)."""
        p = self.params
        a, b = self.cam.undistort(pair)
        if np.linalg.norm(b - a) < 1e-6:
            return None
        j = self._nearest(und, a, b, p.reacquire_max_angle, p.reacquire_max_distance)
        for seg in ([] if j is None else [segs[j]]) + [pair.ravel()]:
            ln = self._lock(image, seg, track_id=tid, min_ratio=p.min_good_ratio)
            if ln is not None:
                return ln
        return None

    @staticmethod
    def _nearest(und, a, b, max_angle, max_dist, exclude=()):
        """Index of the (M, 4) undistorted segment nearest to a-b (angle, distance), or None."""
        if len(und) == 0:
            return None
        d = (b - a) / np.linalg.norm(b - a)
        n = np.array([-d[1], d[0]])
        sd = und[:, 2:] - und[:, :2]
        sd /= np.maximum(np.linalg.norm(sd, axis=1, keepdims=True), 1e-9)
        ang = np.arccos(np.clip(np.abs(sd @ d), 0.0, 1.0))
        mid = 0.5 * (und[:, :2] + und[:, 2:])
        dist = np.abs((mid - a) @ n)
        # overlap along the reference line, so a collinear segment far away is not taken
        ta = (und[:, :2] - a) @ d
        tb = (und[:, 2:] - a) @ d
        L = float(np.linalg.norm(b - a))
        overlap = (np.maximum(ta, tb) > -0.25 * L) & (np.minimum(ta, tb) < 1.25 * L)
        good = (ang <= max_angle) & (dist <= max_dist) & overlap
        for i in exclude:
            good[i] = False
        if not good.any():
            return None
        cost = ang / max_angle + dist / max_dist
        cost[~good] = np.inf
        return int(np.argmin(cost))

    def update(self, image):
        """Track all lines into ``image`` (uint8 mono, same size); return a :class:`TrackFrame`."""
        self._check(image)
        p = self.params
        self._frame += 1
        new, self._new = self._new, []
        for ln, ok in self._track_all(image):      # loop over the (few) lines
            if not ok and not ln.lost:
                # not found at the prediction: once more with twice the range
                ln.track(image, check=False, wide=True)
        self._resolve_duplicates()
        reacquired = []
        for tid, ln in list(self.lines.items()):
            if not ln.lost:
                continue
            ln.frames_lost += 1
            if ln.frames_lost > p.max_lost_frames:
                del self.lines[tid]                 # forgotten; ids are never reused
            elif ln.frames_lost <= p.reacquire_probe_frames and self._probe(image, ln):
                reacquired.append(tid)
        for tid, pair in list(self._pending.items()):
            ln = self._lock_pair(image, pair, np.zeros((0, 4)), np.zeros((0, 4)), tid)
            if ln is not None and not self._duplicate(ln):
                del self._pending[tid]
                self.lines[tid] = ln
                new.append(tid)
        n_active = sum(1 for ln in self.lines.values() if not ln.lost)
        if (not self.endpoint_mode and p.redetect_interval and n_active < self.n_lines
                and self._frame % p.redetect_interval == 0):
            reacquired += self._redetect(image, new)
        return self._output(reacquired, new)

    def _track_all(self, image):
        """Track every active line, the site search batched per edge-model family.

        Returns [(line, tracked)]; a line not tracked is left unchanged (retried by the caller).
        """
        groups = {}
        out = []
        for ln in self.lines.values():
            if ln.lost:
                continue
            sites = ln._sites()
            if sites is None:
                out.append((ln, False))
                continue
            groups.setdefault(ln.family, []).append((ln, sites))
        for fam, items in groups.items():
            if len(items) == 1:
                ln, sites = items[0]
                hit = self.edges.search(image, sites[0], sites[1], self.cam, fam, ln.polarity,
                                        sites[2])
                out.append((ln, ln._finish(sites, hit, commit=False)))
                continue
            sizes = [len(st[0]) for _, st in items]
            q = np.concatenate([st[0] for _, st in items])
            n = np.repeat(np.stack([st[1] for _, st in items]), sizes, axis=0)
            pol = np.repeat([ln.polarity for ln, _ in items], sizes)
            crefs = [st[2] if st[2] is not None else np.full(k, np.nan, np.float32)
                     for (_, st), k in zip(items, sizes)]
            hit = self.edges.search(image, q, n, self.cam, fam, pol, np.concatenate(crefs))
            cuts = np.cumsum(sizes)[:-1]
            parts = [np.split(a, cuts) for a in hit]
            for j, (ln, sites) in enumerate(items):
                out.append((ln, ln._finish(sites, tuple(a[j] for a in parts), commit=False)))
        return out

    def _resolve_duplicates(self):
        """If two tracks collapsed onto one line, the one that jumped there is lost.

        A tentative (unconfirmed) track yields to a confirmed one; otherwise the track that
        moved less this frame was already on the line and keeps it (ties: the one with more
        sites), so a drifting track cannot take over another line's id.
        """
        act = [ln for ln in self.lines.values() if not ln.lost]
        for i, a in enumerate(act):                 # pairs of lines, not sites
            for b in act[i + 1:]:
                if not a.lost and not b.lost and a.same_line(b):
                    if a.confirmed != b.confirmed:
                        (b if a.confirmed else a)._lose()
                    elif abs(a.motion - b.motion) > 1.0:
                        (a if a.motion > b.motion else b)._lose()
                    else:
                        (a if a.n_sites < b.n_sites else b)._lose()

    def _gate(self, ln):
        """(distance px, angle rad) allowed between a lost track's prediction and a candidate."""
        p = self.params
        k = ln.frames_lost
        return (min(p.reacquire_distance + p.reacquire_growth * k, p.reacquire_max_distance),
                min(p.reacquire_angle + p.reacquire_angle_growth * k, p.reacquire_max_angle))

    def _consistent(self, ln, cand):
        """Tell whether a candidate line is consistent with lost track ``ln``'s prediction."""
        if cand.family != ln.family or cand.polarity * (cand.direction @ ln.direction) * \
                ln.polarity < 0:
            return False
        a0, a1 = ln.predicted(ln.frames_lost)
        dist, ang = self._gate(ln)
        angle, off, overlap = _line_gap(a0, a1, cand.p0, cand.p1)
        return angle <= ang and off <= dist and overlap > 0

    def _adopt(self, ln, trial):
        """Give lost track ``ln`` the state of ``trial`` (same object and id)."""
        if ln.h is not None and trial.h @ ln.h < 0:
            trial.h = -trial.h
        trial.id, trial.confirmed = ln.id, True
        trial.v0, trial.v1 = np.zeros(2), np.zeros(2)
        ln.__dict__.update(trial.__dict__)
        self.stats['reacquisitions'] += 1

    def _probe(self, image, ln):
        """Moving-edges probe of lost track ``ln`` at its predicted position (wide range)."""
        a0, a1 = ln.predicted(ln.frames_lost)
        try:
            trial = MovingEdgeLine(self.cam.distort(np.array([a0])).ravel(),
                                   self.cam.distort(np.array([a1])).ravel(), self.cam,
                                   self.params, ln.polarity, ln.id, self.edges, ln.family,
                                   self._wide_search())
        except ValueError:
            return False
        trial.mean_contrast = ln.mean_contrast      # the line's own contrast history
        if not trial.track(image, check=False, wide=True, n_ext=0):
            return False
        for _ in range(2):
            if not trial.track(image, check=False, n_ext=self.params.refine_extremity_sites):
                return False
        if trial.good_ratio < self.params.init_min_good_ratio or \
                trial.scale > self.params.max_scale:
            return False
        trial.weak = 0
        if self._duplicate(trial, exclude=ln.id) or not self._consistent(ln, trial):
            return False
        self._adopt(ln, trial)
        return True

    def _tile_roi(self):
        gx, gy = _TILE_GRIDS[self.params.redetect_tiles]
        h, w = self.shape
        k = self._tile % (gx * gy)
        self._tile += 1
        ov = self.params.detect_min_length
        i, j = k % gx, k // gx
        x0, x1 = w * i / gx - ov, w * (i + 1) / gx + ov
        y0, y1 = h * j / gy - ov, h * (j + 1) / gy + ov
        return (x0, y0, x1 + 1, y1 + 1)

    def _redetect(self, image, new):
        """LSD on the next tile: candidates go to a consistent lost track, else new tracks."""
        p = self.params
        self.stats['redetections'] += 1
        segs = self.redetector.detect(image, self._tile_roi(), p.detect_min_length)
        reacquired = []
        n_active = sum(1 for ln in self.lines.values() if not ln.lost)
        tried = 0
        for seg in segs:
            if n_active >= self.n_lines or tried >= p.detect_candidates * max(
                    self.n_lines - n_active, 1):
                break
            a, b = self.cam.undistort(seg.reshape(2, 2).astype(float))
            if self._on_active_line(a, b):
                continue
            tried += 1
            ln = self._lock(image, seg, family=self.family)
            if ln is None or self._duplicate(ln):
                continue
            lost = [o for o in self.lines.values() if o.lost and self._consistent(o, ln)]
            if lost:
                old = min(lost, key=lambda o: o.frames_lost)
                self._adopt(old, ln)
                reacquired.append(old.id)
            else:
                new.append(self._add(ln, confirmed=p.confirm_frames == 0))
            n_active += 1
        return reacquired

    def _output(self, reacquired, new):
        act = [ln for ln in self.lines.values() if ln.valid]
        if act:
            ids = np.array([ln.id for ln in act], int)
            ends = np.stack([ln.endpoints_px for ln in act])
            normals = np.stack([ln.h for ln in act])
            n_sites = np.array([ln.n_sites for ln in act], int)
            quality = np.array([ln.good_ratio for ln in act])
        else:
            ids = np.zeros(0, int)
            ends = np.zeros((0, 2, 2))
            normals = np.zeros((0, 3))
            n_sites = np.zeros(0, int)
            quality = np.zeros(0)
        lost = [i for i, ln in self.lines.items() if ln.lost] + list(self._pending)
        return TrackFrame(ids, ends, normals, n_sites, quality, lost, reacquired,
                          [i for i in new if i in self.lines])

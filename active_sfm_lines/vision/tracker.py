"""Multi-line moving-edges tracker of straight image lines, in the spirit of ViSP's vpMeLine.

Each tracked line (:class:`MovingEdgeLine`) is a segment sampled by *sites* every
``sample_step`` pixels (Bouthemy's moving edges as used by Marchand et al.). Per frame the
sites are searched along the line normal (:mod:`.edges`), a straight line is fitted to the
surviving sites by IRLS with Tukey's biweight (:mod:`.fit`), the segment ends are pushed
outwards while extra sites beyond them keep matching (extremity seeking) or pulled in to the
outermost inlier, and the sites are resampled uniformly on the new segment for the next
frame. A line with too few inliers is declared lost; :class:`LineTracker` re-detects it with
LSD (:mod:`.detect`) in a region around its last position and gives it back its original id.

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
from .edges import EdgeSearch
from .fit import irls_line, plane_normal


@dataclass
class TrackerParams:
    """Tuning of the moving-edges tracker (lengths in pixels, contrasts in grey levels).

    Attributes:
        sample_step: spacing of the sites along the segment.
        search_range: sites search +-search_range integer steps along the normal.
        profile: 'bar' tracks the centre of a thin ridge/valley of width ``bar_width``
            (mask = mean of the centre minus mean of the flanks); 'edge' tracks a step edge
            (mask = mean of one side minus the other).
        bar_width: expected bar width ('bar' profile).
        edge_half_length: taps on each side of the step ('edge' profile).
        mask_width: taps averaged along the line direction (odd), against noise.
        threshold: minimum mask response of the tracked polarity for a site to match.
        two_sided: 'bar' profile only: require the threshold on *each* flank (centre minus
            left and centre minus right), so that step edges (e.g. occluder borders) do not
            pass as bars.
        min_ratio, max_ratio: accepted range of the likelihood ratio between a candidate's
            contrast and the contrast found there in the previous frame (ViSP's 1-mu1, 1+mu2).
        irls_iterations: IRLS iterations of the robust line fit.
        tukey_c: Tukey biweight constant, in units of the robust (MAD) residual scale.
        min_scale: floor of the robust scale, so that sub-pixel noise does not reject inliers.
        extremity_sites: candidate sites tried beyond each end per frame (extremity seeking).
        extremity_max_gap: isolated failing sites tolerated while extending an end.
        min_sites: a line with fewer inlier sites is lost.
        min_fraction: ...or with fewer than this fraction of its expected sites.
        min_length: ...or shorter than this.
        detect_min_length: LSD segments shorter than this are ignored for initialisation.
        detect_candidates: LSD segments locked per requested line at initialisation.
        refine_iterations: tracking passes on the detection frame to lock a new line.
        refine_extremity_sites: extremity-seeking sites per end during those passes.
        duplicate_angle, duplicate_distance: two lines closer than this (rad, px) are the same.
        reacquire_interval: while lost, re-detection (ROI LSD, ~2-4 ms) runs every this many
            frames.
        reacquire_margin: region of interest margin around the last segment when lost.
        reacquire_growth: margin growth per lost frame (the camera keeps moving).
        reacquire_max_margin: cap of that margin.
        reacquire_angle: max angle (rad) between a candidate and the last line.
        reacquire_distance: max distance of a candidate's midpoint to the last line
            (grows with the margin).
        reacquire_min_length: LSD segments shorter than this are not re-acquisition candidates.
        max_lost_frames: a track lost longer than this is forgotten (its id is never reused).
    """

    sample_step: float = 5.0
    search_range: int = 8
    profile: str = 'bar'
    bar_width: float = 3.0
    edge_half_length: int = 3
    mask_width: int = 3
    threshold: float = 15.0
    two_sided: bool = True
    min_ratio: float = 0.5
    max_ratio: float = 1.5
    irls_iterations: int = 4
    tukey_c: float = 4.685
    min_scale: float = 0.2
    extremity_sites: int = 3
    extremity_max_gap: int = 1
    min_sites: int = 8
    min_fraction: float = 0.3
    min_length: float = 20.0
    detect_min_length: float = 20.0
    detect_candidates: int = 4
    refine_iterations: int = 3
    refine_extremity_sites: int = 20
    duplicate_angle: float = math.radians(3.0)
    duplicate_distance: float = 4.0
    reacquire_interval: int = 1
    reacquire_margin: float = 30.0
    reacquire_growth: float = 3.0
    reacquire_max_margin: float = 120.0
    reacquire_angle: float = math.radians(10.0)
    reacquire_distance: float = 20.0
    reacquire_min_length: float = 20.0
    max_lost_frames: int = 300

    def __post_init__(self):
        """Reject values that would make the tracker meaningless."""
        if self.profile not in ('bar', 'edge'):
            raise ValueError(f"profile must be 'bar' or 'edge', got {self.profile!r}")
        if self.sample_step <= 0 or self.search_range < 1 or self.mask_width < 1:
            raise ValueError('sample_step must be > 0, search_range and mask_width >= 1')
        if self.mask_width % 2 == 0:
            raise ValueError('mask_width must be odd')
        if not 0 < self.min_ratio <= 1 <= self.max_ratio:
            raise ValueError('need 0 < min_ratio <= 1 <= max_ratio')
        if self.min_sites < 2 or self.irls_iterations < 1 or self.reacquire_interval < 1:
            raise ValueError('min_sites must be >= 2, irls_iterations and reacquire_interval '
                             '>= 1')
        if self.extremity_sites < 0 or self.extremity_max_gap < 0:
            raise ValueError('extremity_sites and extremity_max_gap must be >= 0')


def _outward_run(a, max_gap):
    """Count of sites, from the segment end outwards, up to the last inlier before a gap.

    ``a`` holds the inlier flags ordered outwards; a gap is more than ``max_gap`` consecutive
    failures (noise makes isolated failures common at low contrast).
    """
    n = a.size
    fail = np.concatenate([~a, np.ones(max_gap + 1, bool)])
    gap = fail[:n + 1].copy()
    for j in range(1, max_gap + 1):        # over the gap length (0-2), not over sites
        gap &= fail[j:j + n + 1]
    hits = np.flatnonzero(a[:int(np.argmax(gap))])
    return int(hits[-1]) + 1 if hits.size else 0


class MovingEdgeLine:
    """One tracked straight line (moving-edges sites on a segment).

    The segment is held in undistorted pixel coordinates (``p0``, ``p1``); ``endpoints_px``
    gives it in the raw image. ``h`` is the interpretation-plane normal (sign continuous).
    """

    def __init__(self, p0_px, p1_px, camera, params=None, polarity=1, track_id=-1, edges=None):
        """Start a line on the raw-image segment p0_px -> p1_px (not yet locked to the image).

        ``camera`` is a :class:`~.camera.Camera` or a 3x3 K (no distortion); ``edges`` the
        :class:`~.edges.EdgeSearch` of ``params`` to share (None = build one).
        """
        self.cam = camera if isinstance(camera, Camera) else Camera(camera)
        self.p = params or TrackerParams()
        self.edges = edges or EdgeSearch(self.p)
        ends = self.cam.undistort(np.array([p0_px, p1_px], float).reshape(2, 2))
        self.p0, self.p1 = ends[0].copy(), ends[1].copy()
        if np.linalg.norm(self.p1 - self.p0) < 1e-6:
            raise ValueError('segment endpoints coincide')
        self.polarity = 1.0 if polarity >= 0 else -1.0
        self.id = int(track_id)
        self.h = None
        self.lost = False
        self.frames_lost = 0
        self.n_sites = 0
        self.sites_px = np.zeros((0, 2))
        self.mean_contrast = 0.0
        self.motion = 0.0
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

    # -- tracking

    def track(self, image, use_ratio=True, n_ext=None, check=True):
        """Track the line into ``image`` (uint8 mono). Return True if it is still tracked.

        ``use_ratio`` = False skips the likelihood-ratio test (first frames); ``n_ext`` sets
        the number of extremity-seeking sites per end (default ``extremity_sites``).
        """
        if check:
            check_image(image)
        p, cam = self.p, self.cam
        E = p.extremity_sites if n_ext is None else int(n_ext)
        d = self.direction
        n = np.array([-d[1], d[0]])
        L = self.length
        n_int = max(int(math.ceil(L / p.sample_step)), 1)
        step = L / n_int
        # site positions along the segment (from p0): E beyond each end, n_int+1 inside
        s = np.arange(-E, n_int + 1 + E, dtype=np.float64)
        s *= step
        s[:E] = -p.sample_step * np.arange(E, 0, -1)
        s[n_int + 1 + E:] = L + p.sample_step * np.arange(1, E + 1)
        q = self.p0 + s[:, None] * d
        cref = None
        if use_ratio and self._ref_c is not None:
            cref = np.interp(s, self._ref_t, self._ref_c).astype(np.float32)[:, None]
        hit = self.edges.search(image, q, n, cam, self.polarity, cref)
        if hit is None:
            return self._lose()
        idx, found, X, rc = hit
        # --- robust fit (IRLS, Tukey), started from the predicted line allowing a shift
        fit = irls_line(X, (X - self.p0) @ n, p.irls_iterations, p.tukey_c, p.min_scale)
        if fit is None:
            return self._lose()
        m, dn, nn, w = fit
        if dn @ d < 0:     # keep p0 -> p1 orientation, hence the normal and polarity
            dn, nn = -dn, -nn
        # --- extremity seeking / retraction: contiguous inliers from the old ends outward
        inl_all = np.zeros(len(s), bool)
        inl_all[idx] = w > 0
        lo_ext = _outward_run(inl_all[E - 1::-1], p.extremity_max_gap) if E else 0
        hi_ext = _outward_run(inl_all[n_int + 1 + E:], p.extremity_max_gap) if E else 0
        interior = np.flatnonzero(inl_all[E:n_int + 1 + E])
        if interior.size == 0:
            return self._lose()
        lo = E - lo_ext if lo_ext else E + interior[0]
        hi = n_int + E + hi_ext if hi_ext else E + interior[-1]
        pick = (w > 0) & (idx >= lo) & (idx <= hi)
        n_pick = int(pick.sum())
        if n_pick < max(p.min_sites, p.min_fraction * (n_int + 1)):
            return self._lose()
        Xp = X[pick]
        t = (Xp - m) @ dn
        t0, t1 = float(t.min()), float(t.max())
        if t1 - t0 < p.min_length:
            return self._lose()
        prev_mid = 0.5 * (self.p0 + self.p1)
        self.p0 = m + t0 * dn
        self.p1 = m + t1 * dn
        # how far the line jumped this frame: decides which of two colliding tracks is genuine
        self.motion = abs(float((prev_mid - m) @ nn))
        # --- state for the next frame
        order = np.argsort(t)
        self._ref_t = (t - t0)[order]
        self._ref_c = rc[pick][order]
        self.mean_contrast = float(self._ref_c.sum()) / n_pick
        self.sites_px = found[pick][order]
        self.n_sites = n_pick
        wp = w[pick][order]
        h = plane_normal(cam.normalized(Xp[order]), wp)
        if self.h is not None and h @ self.h < 0:
            h = -h
        self.h = h
        self.lost = False
        self.frames_lost = 0
        return True

    def _lose(self):
        self.lost = True
        self.n_sites = 0
        return False

    def refine(self, image, iterations=None):
        """Lock a freshly placed segment onto the image (no ratio test, long extension)."""
        ok = False
        for _ in range(iterations or self.p.refine_iterations):
            ok = self.track(image, use_ratio=False, n_ext=self.p.refine_extremity_sites)
            if not ok:
                return False
        return ok

    def same_line(self, other):
        """Tell whether ``other`` (a MovingEdgeLine) lies on nearly the same, overlapping line."""
        return _same_line(self.p0, self.p1, other.p0, other.p1, self.p.duplicate_angle,
                          self.p.duplicate_distance)


def _line_angle(d1, d2):
    return math.acos(min(abs(float(d1 @ d2)), 1.0))


def _same_line(a0, a1, b0, b1, max_angle, max_dist):
    """Two undistorted segments are the same line: parallel, close, overlapping."""
    da = (a1 - a0) / np.linalg.norm(a1 - a0)
    db = (b1 - b0) / np.linalg.norm(b1 - b0)
    if _line_angle(da, db) > max_angle:
        return False
    na = np.array([-da[1], da[0]])
    mb = 0.5 * (b0 + b1)
    if abs((mb - a0) @ na) > max_dist:
        return False
    ta = sorted([0.0, float((a1 - a0) @ da)])
    tb = sorted([float((b0 - a0) @ da), float((b1 - a0) @ da)])
    return min(ta[1], tb[1]) > max(ta[0], tb[0])


# ----------------------------------------------------------------------------- several lines

@dataclass
class TrackFrame:
    """Tracker output for one frame (only lines tracked in this frame).

    Attributes:
        ids: (M,) persistent track ids.
        endpoints: (M, 2, 2) segment ends in raw image pixels.
        normals: (M, 3) unit interpretation-plane normals h (camera optical frame).
        n_sites: (M,) inlier sites per line.
        lost_ids: ids currently lost (awaiting re-acquisition).
        reacquired_ids: ids re-acquired in this frame.
    """

    ids: np.ndarray
    endpoints: np.ndarray
    normals: np.ndarray
    n_sites: np.ndarray
    lost_ids: list = field(default_factory=list)
    reacquired_ids: list = field(default_factory=list)


class LineTracker:
    """Tracks several lines with persistent ids; re-acquires lost ones with a local LSD."""

    def __init__(self, K, D=None, params=None, image_size=None):
        """Set the camera (K 3x3, plumb_bob D) and parameters; image_size = (w, h) optional.

        Without ``image_size`` the first image sets it. See :class:`~.camera.Camera` for the
        checks (ValueError).
        """
        self.cam = Camera(K, D, image_size)
        self.params = params or TrackerParams()
        self.edges = EdgeSearch(self.params)
        self.detector = SegmentDetector()
        self.shape = None if self.cam.size is None else self.cam.size[::-1]    # (h, w)
        self.lines = {}          # id -> MovingEdgeLine (tracked or lost)
        self._next_id = 0

    # -- helpers

    def _check(self, image):
        check_image(image, self.shape)
        if self.shape is None:
            self.cam.check_size(image.shape[::-1])
            self.shape = image.shape

    def _new_line(self, seg, polarity, track_id=-1):
        return MovingEdgeLine(seg[:2], seg[2:], self.cam, self.params, polarity, track_id,
                              self.edges)

    def _lock(self, image, seg, polarity=None, track_id=-1):
        """Refine a detected segment; polarity None tries both. Returns the line or None."""
        best = None
        for pol in ((1, -1) if polarity is None else (polarity,)):
            try:
                ln = self._new_line(seg, pol, track_id)
            except ValueError:
                return None
            if ln.refine(image):
                score = ln.n_sites * ln.mean_contrast
                if best is None or score > best[0]:
                    best = (score, ln)
        return None if best is None else best[1]

    def _duplicate(self, line, exclude=None):
        return any(o is not line and o.id != exclude and not o.lost and line.same_line(o)
                   for o in self.lines.values())

    def _on_active_line(self, a, b, exclude):
        p = self.params
        return any(o.id != exclude and not o.lost
                   and _same_line(o.p0, o.p1, a, b, p.reacquire_angle, p.duplicate_distance)
                   for o in self.lines.values())

    def _add(self, line):
        line.id = self._next_id
        self._next_id += 1
        self.lines[line.id] = line
        return line.id

    # -- public API

    def initialize(self, image, n_lines=3, endpoints=None):
        """Start tracks from LSD on ``image``; return their ids.

        Either the ``n_lines`` longest distinct segments are taken, or, with ``endpoints``
        = (M, 2, 2) approximate raw-pixel end pairs, the LSD segment nearest to each pair (the
        pair itself if none is near). Every segment is then locked by moving-edges passes
        (both polarities are tried). Raises ValueError if an endpoint pair cannot be locked.
        """
        self._check(image)
        p = self.params
        segs = self.detector.detect(image, min_length=p.detect_min_length)
        ids = []
        if endpoints is None:
            # lock a few more candidates than needed (LSD fragments lines at low contrast),
            # then keep the longest distinct locked lines
            locked = []
            for seg in segs[:p.detect_candidates * max(n_lines, 1)]:
                ln = self._lock(image, seg)
                if ln is not None:
                    locked.append(ln)
            locked.sort(key=lambda ln: -ln.length)
            for ln in locked:
                if len(ids) >= n_lines:
                    break
                if not self._duplicate(ln):
                    ids.append(self._add(ln))
            return ids
        ends = np.asarray(endpoints, dtype=float)
        if ends.ndim != 3 or ends.shape[1:] != (2, 2):
            raise ValueError(f'endpoints must have shape (M, 2, 2), got {ends.shape}')
        und = (self.cam.undistort(segs.reshape(-1, 2).astype(float)).reshape(-1, 4)
               if len(segs) else segs)
        for pair in ends:                             # loop over requested lines
            a, b = self.cam.undistort(pair)
            j = self._nearest(und, a, b, p.reacquire_angle, p.reacquire_distance)
            ln = self._lock(image, pair.ravel() if j is None else segs[j])
            if ln is None:
                raise ValueError(f'no line could be locked near endpoints {pair.tolist()}')
            ids.append(self._add(ln))
        return ids

    @staticmethod
    def _nearest(und, a, b, max_angle, max_dist, exclude=()):
        """Index of the (M, 4) undistorted segment nearest to a-b (angle, distance), or None."""
        if len(und) == 0:
            return None
        d = (b - a) / np.linalg.norm(b - a)
        n = np.array([-d[1], d[0]])
        sd = und[:, 2:] - und[:, :2]
        sd /= np.linalg.norm(sd, axis=1, keepdims=True)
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
        for ln in self.lines.values():             # loop over the (few) lines
            if not ln.lost:
                ln.track(image, check=False)
        self._resolve_duplicates()
        reacquired = []
        for tid, ln in list(self.lines.items()):
            if not ln.lost:
                continue
            ln.frames_lost += 1
            if ln.frames_lost % p.reacquire_interval == 0 and self._reacquire(image, ln):
                reacquired.append(tid)
            elif ln.frames_lost > p.max_lost_frames:
                del self.lines[tid]                 # forgotten; ids are never reused
        return self._output(reacquired)

    def _resolve_duplicates(self):
        """If two tracks collapsed onto one line, the one that jumped there is lost.

        The track that moved less this frame was already on the line and keeps it (ties: the
        one with more sites), so a drifting track cannot take over another line's id.
        """
        act = [ln for ln in self.lines.values() if not ln.lost]
        for i, a in enumerate(act):                 # pairs of lines, not sites
            for b in act[i + 1:]:
                if not a.lost and not b.lost and a.same_line(b):
                    if abs(a.motion - b.motion) > 1.0:
                        (a if a.motion > b.motion else b)._lose()
                    else:
                        (a if a.n_sites < b.n_sites else b)._lose()

    def _reacquire(self, image, ln):
        """Look for ``ln`` again near its last position with LSD in a region of interest."""
        p = self.params
        grow = min(p.reacquire_margin + p.reacquire_growth * ln.frames_lost,
                   p.reacquire_max_margin)
        ends_px = ln.endpoints_px
        x0, y0 = ends_px.min(0) - grow
        x1, y1 = ends_px.max(0) + grow
        segs = self.detector.detect(image, (x0, y0, x1 + 1, y1 + 1), p.reacquire_min_length)
        if len(segs) == 0:
            return False
        und = self.cam.undistort(segs.reshape(-1, 2).astype(float)).reshape(-1, 4)
        dist_tol = p.reacquire_distance + (grow - p.reacquire_margin)
        tried = []
        for _ in range(3):                          # a few candidates, best first
            j = self._nearest(und, ln.p0, ln.p1, p.reacquire_angle, dist_tol, tried)
            if j is None:
                return False
            tried.append(j)
            # a candidate on another tracked line belongs to that line
            if self._on_active_line(und[j, :2], und[j, 2:], ln.id):
                continue
            new = self._extended_candidate(ln, und[j])
            trial = self._lock(image, self.cam.distort(new).ravel(), ln.polarity, ln.id)
            if trial is None or self._duplicate(trial, exclude=ln.id):
                continue
            if _line_angle(trial.direction, ln.direction) > p.reacquire_angle:
                continue
            # the sign of h continues from the last tracked normal
            if ln.h is not None and trial.h @ ln.h < 0:
                trial.h = -trial.h
            ln.__dict__.update(trial.__dict__)      # same object and id, new state
            return True
        return False

    @staticmethod
    def _extended_candidate(ln, und_seg):
        """Candidate segment stretched to cover the projection of the last known extent."""
        a, b = und_seg[:2], und_seg[2:]
        d = (b - a) / np.linalg.norm(b - a)
        if d @ ln.direction < 0:
            a, b, d = b, a, -d
        t = np.array([0.0, (b - a) @ d, (ln.p0 - a) @ d, (ln.p1 - a) @ d])
        return np.array([a + t.min() * d, a + t.max() * d])

    def _output(self, reacquired):
        act = [ln for ln in self.lines.values() if not ln.lost]
        if act:
            ids = np.array([ln.id for ln in act], int)
            ends = np.stack([ln.endpoints_px for ln in act])
            normals = np.stack([ln.h for ln in act])
            n_sites = np.array([ln.n_sites for ln in act], int)
        else:
            ids = np.zeros(0, int)
            ends = np.zeros((0, 2, 2))
            normals = np.zeros((0, 3))
            n_sites = np.zeros(0, int)
        lost = [i for i, ln in self.lines.items() if ln.lost]
        return TrackFrame(ids, ends, normals, n_sites, lost, reacquired)

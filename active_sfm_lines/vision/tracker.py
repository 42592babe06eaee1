"""Moving-edges tracker of straight image lines, in the spirit of ViSP's vpMeLine.

Each tracked line (:class:`MovingEdgeLine`) is a segment sampled by *sites* every
``sample_step`` pixels (Bouthemy's moving edges as used by Marchand et al.). Per frame and per
site, a 1D oriented mask is correlated with the image profile along the local line normal over
+-``search_range`` pixels; the strongest response of the tracked polarity that passes the
absolute ``threshold`` and the likelihood-ratio test against the contrast seen at that place in
the previous frame is kept, refined to sub-pixel by a parabola. A straight line is fitted to the
surviving sites by IRLS with Tukey's biweight, the segment ends are pushed outwards while
extra sites beyond them keep matching (extremity seeking) or pulled in to the outermost inlier,
and the sites are resampled uniformly on the new segment for the next frame. A line with too
few inliers is declared lost; :class:`LineTracker` re-detects it with LSD in a region around
its last position and gives it back its original id.

Geometry. The line model lives in *undistorted* pixel coordinates (straight lines stay
straight); sites are mapped through the plumb_bob distortion to the raw image to be searched
along the local (distorted) normal, and found points are undistorted before fitting. The output
normal h is the unit normal of the interpretation plane in the camera optical frame (REP-103),
h = normalize(K^T l) for the undistorted pixel line l, with a sign kept continuous per track.

All sites of a line are handled in single array operations (one ``cv2.remap`` and one matrix
product per line per frame); only the lines themselves are iterated in Python. No rclpy.
"""

from dataclasses import dataclass, field
import math

import cv2
import numpy as np

_TERM = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 40, 1e-12)
_TERM_FAST = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 10, 1e-6)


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


# ----------------------------------------------------------------------------- validation

def check_image(image, shape=None):
    """Raise ValueError unless ``image`` is a non-empty 2-D uint8 array (of ``shape``)."""
    if not isinstance(image, np.ndarray):
        raise ValueError(f'image must be a numpy array, got {type(image).__name__}')
    if image.ndim != 2:
        raise ValueError(f'image must be single-channel 2-D (H, W), got shape {image.shape}')
    if image.size == 0 or min(image.shape) < 8:
        raise ValueError(f'image is empty or too small: shape {image.shape}')
    if image.dtype != np.uint8:
        raise ValueError(f'image must be uint8, got dtype {image.dtype}')
    if shape is not None and image.shape != tuple(shape):
        raise ValueError(f'image shape {image.shape} differs from the tracker image shape '
                         f'{tuple(shape)}')


def check_camera(K, D=None):
    """Return (K, D) as float64 arrays; ValueError unless K is pinhole and D plumb_bob."""
    K = np.asarray(K, dtype=float)
    if K.shape != (3, 3):
        raise ValueError(f'K must be a 3x3 matrix, got shape {K.shape}')
    if not np.all(np.isfinite(K)):
        raise ValueError('K contains non-finite values')
    if K[0, 0] <= 0 or K[1, 1] <= 0 or not np.allclose(K[2], [0.0, 0.0, 1.0]) or K[1, 0]:
        raise ValueError('K must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0')
    if K[0, 1]:
        # OpenCV's distortion functions ignore the skew term, so it would be inconsistent
        raise ValueError('K must have zero skew (K[0, 1] = 0), as OpenCV distortion assumes')
    D = np.zeros(5) if D is None else np.asarray(D, dtype=float).ravel()
    if D.size == 0:
        D = np.zeros(5)
    if D.size == 4:
        D = np.append(D, 0.0)
    if D.size != 5 or not np.all(np.isfinite(D)):
        raise ValueError(f'D must hold 4 or 5 finite plumb_bob coefficients (k1 k2 p1 p2 [k3]),'
                         f' got {D.size}')
    return K, D


def check_camera_image(K, shape):
    """Raise ValueError if the principal point of K lies outside an image of ``shape``."""
    h, w = shape
    cx, cy = K[0, 2], K[1, 2]
    if not (0 <= cx <= w and 0 <= cy <= h):
        raise ValueError(f'K does not match the image: principal point ({cx:g}, {cy:g}) lies '
                         f'outside the {w}x{h} image')


# ----------------------------------------------------------------------------- camera model

class Camera:
    """Pinhole + plumb_bob camera: distortion to and from undistorted pixel coordinates."""

    def __init__(self, K, D=None):
        """Validate and store K (3x3) and D (plumb_bob, None = no distortion)."""
        self.K, self.D = check_camera(K, D)
        self.distorted = bool(np.any(self.D != 0))
        self.f = np.array([self.K[0, 0], self.K[1, 1]])
        self.c = self.K[:2, 2].copy()

    def normalized(self, u):
        """Undistorted pixels (N, 2) -> normalized image coordinates (N, 2)."""
        return (u - self.c) / self.f

    def distort(self, u):
        """Undistorted pixels (N, 2) -> raw (distorted) pixels (N, 2), as cv2.projectPoints."""
        if not self.distorted:
            return u
        k1, k2, p1, p2, k3 = self.D
        xy = self.normalized(u)
        x, y = xy[:, 0], xy[:, 1]
        r2 = x * x + y * y
        rad = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xd = x * rad + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
        yd = y * rad + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
        return np.stack([xd, yd], 1) * self.f + self.c

    def undistort(self, px, normalized=False, accurate=False):
        """Raw pixels (N, 2) -> undistorted pixels (or normalized coordinates) (N, 2)."""
        px = np.asarray(px, dtype=np.float64)
        if not self.distorted:
            return self.normalized(px) if normalized else px
        P = None if normalized else self.K
        out = cv2.undistortPoints(px.reshape(-1, 1, 2), self.K, self.D, P=P,
                                  criteria=_TERM if accurate else _TERM_FAST)
        return out.reshape(-1, 2)


def _med(a):
    """Median of a 1-D array (upper median for even sizes): np.median is ~10x slower here."""
    k = a.size // 2
    return float(np.partition(a, k)[k])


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


def _tls(X, w=None):
    """Weighted total-least-squares line through (N, 2) points: centroid, direction, normal."""
    if w is None:
        w = np.ones(len(X))
    sw = w.sum()
    m = (w @ X) / sw
    Y = X - m
    wy0 = w * Y[:, 0]
    sxx, sxy, syy = wy0 @ Y[:, 0], wy0 @ Y[:, 1], (w * Y[:, 1]) @ Y[:, 1]
    # major axis of the 2x2 scatter matrix in closed form (cheaper than eigh)
    th = 0.5 * math.atan2(2.0 * sxy, sxx - syy)
    c, s = math.cos(th), math.sin(th)
    return m, np.array([c, s]), np.array([-s, c])


def _plane_normal(xn, w=None):
    """Return unit h of the TLS line through normalized points, h.(x_first x x_last) > 0."""
    m, d, n = _tls(xn, w)
    h = np.array([n[0], n[1], -(n @ m)])
    h /= math.sqrt(h @ h)
    (ax, ay), (bx, by) = xn[0], xn[-1]
    # sign from h . (a x b) with a = (ax, ay, 1), b = (bx, by, 1)
    if h[0] * (ay - by) + h[1] * (bx - ax) + h[2] * (ax * by - ay * bx) < 0:
        h = -h
    return h


def normal_from_points(points_px, K, D=None, weights=None):
    """Interpretation-plane unit normal h of a line through raw (distorted) pixel points.

    The points are undistorted to normalized image coordinates (cv2.undistortPoints, iterated
    to convergence), a (weighted) total-least-squares line n^T (x, y, 1) = 0 is fitted and
    h = n / |n|, i.e. normalize(K^T l) for the undistorted pixel line l. The sign is chosen so
    that h . (x_first x x_last) > 0, matching normalize(P1 x P2) for points ordered P1 -> P2.

    Args:
        points_px: (N, 2) raw pixel coordinates, N >= 2, not all equal.
        K: 3x3 intrinsics. D: plumb_bob coefficients or None.
        weights: optional (N,) non-negative weights.

    Returns:
        (3,) unit normal in the camera optical frame.
    """
    cam = Camera(K, D)
    pts = np.asarray(points_px, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 2:
        raise ValueError(f'points_px must have shape (N, 2) with N >= 2, got {pts.shape}')
    if not np.all(np.isfinite(pts)):
        raise ValueError('points_px contains non-finite values')
    if weights is not None:
        weights = np.asarray(weights, dtype=float).ravel()
        if weights.shape != (pts.shape[0],) or np.any(weights < 0) or weights.sum() <= 0:
            raise ValueError('weights must be (N,) non-negative with a positive sum')
    xn = cam.undistort(pts, normalized=True, accurate=True)
    if np.ptp(xn, axis=0).max() < 1e-12:
        raise ValueError('points_px are all equal: the line is undefined')
    return _plane_normal(xn, weights)


# ----------------------------------------------------------------------------- line detection

class SegmentDetector:
    """Full-image or ROI line segment detection: OpenCV LSD, else FLD, else Canny+Hough.

    LSD (``cv2.createLineSegmentDetector``) is back in OpenCV >= 4.5.1. If a build lacks it
    (older 4.x builds raise at detect time), ``cv2.ximgproc.createFastLineDetector`` from
    opencv-contrib is used, else a documented fallback: Canny edges (thresholds 50/150) and
    the probabilistic Hough transform (1 px, 1 deg, votes = min_length / 2, gap 3 px), whose
    segments are coarser but are only used to seed the moving-edges refinement.
    """

    def __init__(self):
        """Pick the best available backend once."""
        self.backend = 'hough'
        self._det = None
        probe = np.zeros((32, 32), np.uint8)
        probe[8:24, 8:24] = 255
        try:
            det = cv2.createLineSegmentDetector()
            det.detect(probe)
            self._det, self.backend = det, 'lsd'
            return
        except (cv2.error, AttributeError):
            pass
        try:
            det = cv2.ximgproc.createFastLineDetector()
            det.detect(probe)
            self._det, self.backend = det, 'fld'
        except (cv2.error, AttributeError):
            pass

    def detect(self, image, roi=None, min_length=0.0):
        """Segments (M, 4) as x1, y1, x2, y2 in full-image pixels, longest first.

        ``roi`` = (x0, y0, x1, y1) restricts the search (end-exclusive, clipped to the image).
        """
        x0 = y0 = 0
        if roi is not None:
            h, w = image.shape
            x0, y0 = max(int(roi[0]), 0), max(int(roi[1]), 0)
            x1, y1 = min(int(roi[2]), w), min(int(roi[3]), h)
            if x1 - x0 < 8 or y1 - y0 < 8:
                return np.zeros((0, 4), np.float32)
            image = np.ascontiguousarray(image[y0:y1, x0:x1])
        if self.backend == 'hough':
            edges = cv2.Canny(image, 50, 150)
            segs = cv2.HoughLinesP(edges, 1, np.pi / 180, max(int(min_length / 2), 10),
                                   minLineLength=max(min_length, 10), maxLineGap=3)
        else:
            segs = self._det.detect(image)
            segs = segs[0] if isinstance(segs, tuple) else segs
        if segs is None or len(segs) == 0:
            return np.zeros((0, 4), np.float32)
        segs = np.asarray(segs, np.float32).reshape(-1, 4) + np.float32([x0, y0, x0, y0])
        length = np.hypot(segs[:, 2] - segs[:, 0], segs[:, 3] - segs[:, 1])
        keep = length >= min_length
        order = np.argsort(-length[keep])
        return segs[keep][order]


# ----------------------------------------------------------------------------- one line

class _Masks:
    """Sampling grid and response matrix shared by all lines with the same parameters."""

    def __init__(self, p):
        R = int(p.search_range)
        if p.profile == 'bar':
            half = p.bar_width / 2.0
            m = int(math.ceil(half + 1.5))
            u = np.arange(-m, m + 1)
            centre = np.abs(u) <= half
            k = np.where(centre, 1.0 / centre.sum(), -1.0 / (~centre).sum())
            left = u < -half
            # centre minus the left flank alone; the right one follows as 2 * k - k_left
            k_left = np.where(centre, 1.0 / centre.sum(), np.where(left, -1.0 / left.sum(), 0))
        else:
            m = int(p.edge_half_length)
            u = np.arange(-m, m + 1)
            k = np.sign(u) / m
        self.two_sided = p.profile == 'bar' and p.two_sided
        kernels = [k, k_left] if self.two_sided else [k]
        self.R = R
        # responses at offsets -(R+1)..R+1: the outer two only serve the sub-pixel parabola
        self.n_resp = 2 * R + 3
        reach = R + 1 + m
        self.offsets = np.arange(-reach, reach + 1, dtype=np.float32)   # along the normal
        M = self.offsets.size
        W = int(p.mask_width)
        self.tangent = (np.arange(W, dtype=np.float32) - (W - 1) / 2.0)
        # grid columns: all (tangent, normal) pairs, tangent-major
        self.grid_n = np.tile(self.offsets, W)
        self.grid_t = np.repeat(self.tangent, M)
        # response = samples (Ns, W*M) @ A: averages along the tangent and correlates the mask
        # along the normal in one matrix product
        A = np.zeros((W, M, len(kernels), self.n_resp))
        for j in range(self.n_resp):      # builds a constant matrix once, not per site
            for i, ker in enumerate(kernels):
                A[:, j:j + 2 * m + 1, i, j] = ker / W
        self.A = A.reshape(W * M, len(kernels) * self.n_resp).astype(np.float32)
        self.reach = float(reach)
        self.half_w = float((W - 1) / 2.0)


class MovingEdgeLine:
    """One tracked straight line (moving-edges sites on a segment).

    The segment is held in undistorted pixel coordinates (``p0``, ``p1``); ``endpoints_px``
    gives it in the raw image. ``h`` is the interpretation-plane normal (sign continuous).
    """

    def __init__(self, p0_px, p1_px, camera, params=None, polarity=1, track_id=-1, masks=None):
        """Start a line on the raw-image segment p0_px -> p1_px (not yet locked to the image).

        ``camera`` is a :class:`Camera` or a 3x3 K (no distortion).
        """
        self.cam = camera if isinstance(camera, Camera) else Camera(camera)
        self.p = params or TrackerParams()
        self.masks = masks or _Masks(self.p)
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
        self.n_expected = 0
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
        p, mk, cam = self.p, self.masks, self.cam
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
        if cam.distorted:
            # search along the normal of the *distorted* curve at each site
            both = cam.distort(np.vstack([q, q + n]))
            qd = both[:len(q)]
            nd = both[len(q):] - qd
            nd /= np.linalg.norm(nd, axis=1, keepdims=True)
            nx, ny = nd[:, 0:1], nd[:, 1:2]
        else:
            qd = q
            nx, ny = n[0], n[1]
        qd32 = qd.astype(np.float32)
        nx32, ny32 = np.float32(nx), np.float32(ny)
        # sample grid: point + o * normal + t * tangent, tangent = (ny, -nx)
        mapx = qd32[:, 0:1] + mk.grid_n * nx32 + mk.grid_t * ny32
        mapy = qd32[:, 1:2] + mk.grid_n * ny32 - mk.grid_t * nx32
        h_img, w_img = image.shape
        # a site is usable only if its whole search window lies inside the image
        anx, any_ = np.abs(nx), np.abs(ny)
        ex = (mk.reach * anx + mk.half_w * any_).ravel()
        ey = (mk.reach * any_ + mk.half_w * anx).ravel()
        inside = ((qd[:, 0] >= ex) & (qd[:, 0] <= w_img - 1 - ex)
                  & (qd[:, 1] >= ey) & (qd[:, 1] <= h_img - 1 - ey))
        samples = cv2.remap(image, mapx, mapy, cv2.INTER_LINEAR)
        resp = samples.astype(np.float32) @ mk.A
        R, nr = mk.R, mk.n_resp
        if mk.two_sided:
            # weaker of the two centre-minus-flank contrasts: a step edge has one side ~0
            side = np.abs(resp[:, nr + 1:-1] - resp[:, 1:nr - 1])
            resp = resp[:, :nr]
        if self.polarity < 0:
            resp = -resp
        inner = resp[:, 1:-1]                      # offsets -R..R
        valid = (inner - side if mk.two_sided else inner) >= p.threshold
        if use_ratio and self._ref_c is not None:
            cref = np.interp(s, self._ref_t, self._ref_c).astype(np.float32)[:, None]
            valid &= (inner >= p.min_ratio * cref) & (inner <= p.max_ratio * cref)
        score = np.where(valid, inner, -np.inf)
        k = score.argmax(1)
        rows = np.arange(len(s))
        ok = valid[rows, k] & inside
        idx = np.flatnonzero(ok)
        if idx.size < max(p.min_sites, 2):
            return self._lose()
        k = k[idx]
        rc = resp[idx, k + 1]
        rm = resp[idx, k]
        rp = resp[idx, k + 2]
        den = rm - 2.0 * rc + rp
        # sub-pixel peak of the parabola through the three responses around the maximum
        delta = np.where(den < 0, 0.5 * (rm - rp) / np.where(den < 0, den, -1.0), 0.0)
        off = (k - R) + np.minimum(np.maximum(delta, -0.5), 0.5)
        if cam.distorted:
            found = qd[idx] + off[:, None] * nd[idx]
            X = cam.undistort(found)
        else:
            found = qd[idx] + off[:, None] * n
            X = found
        # --- robust fit (IRLS, Tukey), started from the predicted line allowing a shift
        r = (X - self.p0) @ n
        r -= _med(r)
        c_t, min_s = p.tukey_c, p.min_scale
        for _ in range(p.irls_iterations):
            scale = max(1.4826 * _med(np.abs(r)), min_s)
            w = np.maximum(1.0 - (r * (1.0 / (c_t * scale))) ** 2, 0.0)
            w *= w
            if w.sum() <= 1e-9:
                return self._lose()
            m, dn, nn = _tls(X, w)
            r = (X - m) @ nn
        scale = max(1.4826 * _med(np.abs(r)), min_s)
        w = np.maximum(1.0 - (r * (1.0 / (c_t * scale))) ** 2, 0.0)
        w *= w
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
        self.n_expected = n_int + 1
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
        h = _plane_normal(cam.normalized(Xp[order]), wp)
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
        """Set the camera (K 3x3, plumb_bob D) and parameters; image_size = (w, h) optional."""
        self.cam = Camera(K, D)
        self.params = params or TrackerParams()
        self.masks = _Masks(self.params)
        self.detector = SegmentDetector()
        self.shape = None
        if image_size is not None:
            w, h = (int(v) for v in image_size)
            check_camera_image(self.cam.K, (h, w))
            self.shape = (h, w)
        self.lines = {}          # id -> MovingEdgeLine (tracked or lost)
        self._next_id = 0

    # -- helpers

    def _check(self, image):
        check_image(image, self.shape)
        if self.shape is None:
            check_camera_image(self.cam.K, image.shape)
            self.shape = image.shape

    def _new_line(self, seg, polarity, track_id=-1):
        return MovingEdgeLine(seg[:2], seg[2:], self.cam, self.params, polarity, track_id,
                              self.masks)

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

    @property
    def active_ids(self):
        """Ids of the lines currently tracked."""
        return [i for i, ln in self.lines.items() if not ln.lost]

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

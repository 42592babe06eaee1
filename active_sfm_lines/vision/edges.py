"""Moving-edge sites: the oriented contrast search along the line normal (Bouthemy, ViSP's vpMe).

At each site of a line a 1D oriented mask is correlated with the image profile along the local
line normal over +-``search_range`` pixels, averaged over ``mask_width`` taps along the line.
Two edge models (*families*) share one sampling grid:

- ``'edge'``: a step edge, mask = mean of the ``edge_half_length`` taps after the site minus
  the mean of those before it (positive when the image gets brighter along +n);
- ``'bar'``: a thin ridge/valley of width ``bar_width``, mask = centre mean minus flank mean;
  with ``two_sided`` each flank alone must pass the threshold, so that step edges (e.g. an
  occluder's border) do not pass as bars.

A candidate of the tracked polarity is *valid* when its contrast passes the absolute
``threshold`` (ViSP's likelihood threshold, here in grey levels), when it lies within
[``min_ratio``, ``max_ratio``] times the contrast expected at that site (ViSP's 1 - mu1,
1 + mu2 test against the site's contrast in the previous frame; ``cref``) and, with
``max_site_angle`` > 0, when the local edge orientation agrees with the line's: the
tangential change of the image across the mask window, relative to the contrast, estimates
the tangent of the angle between the image edge and the tracked line (a texture edge that
merely crosses the search segment is oblique and fails). The strongest valid candidate is
kept (less ``offset_penalty`` grey levels per px away from the predicted position) and refined
to sub-pixel by a parabola. Per site the outcome is one of the ViSP states
:data:`GOOD`, :data:`CONTRAST` (a candidate passed the threshold but not the contrast or
orientation test), :data:`THRESHOLD` (none passed the threshold) and :data:`OUTSIDE`.

Sites are given in *undistorted* pixels; with distortion they are mapped to the raw image and
searched along the normal of the distorted curve, and the found points are undistorted again.
All sites of a line are handled in single array operations: one bilinear sampling
(:func:`bilinear`) and one matrix product per line per frame.
"""

import math

import numpy as np

#: site states (ViSP's vpMeSite: NO_SUPPRESSION, CONTRAST, THRESHOLD; M_ESTIMATOR is the fit's)
GOOD, CONTRAST, THRESHOLD, OUTSIDE, M_ESTIMATOR = 0, 1, 2, 3, 4
FAMILIES = ('edge', 'bar')


def bilinear(image, mapx, mapy):
    """Sample ``image`` (H, W) at (mapx, mapy) by exact bilinear interpolation (float32).

    Points outside [0, W-1] x [0, H-1] give 0. Not ``cv2.remap``: OpenCV 4 rounds the
    coordinates to 1/32 px (errors of several grey levels) and OpenCV 5 does not, so the
    tracker's sub-pixel edges would depend on the installed OpenCV.
    """
    h, w = image.shape
    ok = (mapx >= 0) & (mapx <= w - 1) & (mapy >= 0) & (mapy <= h - 1)     # False for NaN
    every = ok.all()
    if not every:
        mapx, mapy = np.where(ok, mapx, 0), np.where(ok, mapy, 0)
    xf = np.clip(np.floor(mapx), 0, w - 2)
    yf = np.clip(np.floor(mapy), 0, h - 2)
    ax, ay = mapx - xf, mapy - yf
    i = yf.astype(np.intp)                   # in integers: a float32 w y + x is inexact
    i *= w                                   # beyond 2^24 pixels (a 20 MP camera)
    i += xf.astype(np.intp)
    flat = image.ravel()
    top = flat.take(i).astype(np.float32)
    right = flat.take(i + 1).astype(np.float32)
    bottom = flat.take(i + w).astype(np.float32)
    out = flat.take(i + (w + 1)).astype(np.float32)
    right -= top                     # in place: top + ax (right - top), likewise below
    right *= ax
    top += right
    out -= bottom
    out *= ax
    out += bottom
    out -= top
    out *= ay
    out += top
    if not every:
        out[~ok] = 0.0
    return out


def _bar_kernels(bar_width):
    """Bar masks on taps -m..m: centre minus flanks, centre minus the left flank, m."""
    half = bar_width / 2.0
    m = int(math.ceil(half + 1.5))
    u = np.arange(-m, m + 1)
    centre = np.abs(u) <= half
    k = np.where(centre, 1.0 / centre.sum(), -1.0 / (~centre).sum())
    left = u < -half
    k_left = np.where(centre, 1.0 / centre.sum(), np.where(left, -1.0 / left.sum(), 0))
    return k, k_left, m


class EdgeSearch:
    """Sampling grid and response matrices of the masks, shared by all lines of one tracker.

    ``params`` is the tracker's :class:`~active_sfm_lines.vision.tracker.TrackerParams`: the
    mask geometry (``search_range``, ``bar_width``, ``edge_half_length``, ``mask_width``,
    ``two_sided``) is fixed here; ``threshold``, ``min_ratio``, ``max_ratio`` and
    ``max_site_angle`` are read at each search.
    """

    def __init__(self, params):
        """Build the sampling grid and the (taps, responses) matrices of both families once."""
        p = self.p = params
        R = self.R = int(p.search_range)
        kb, kb_left, mb = _bar_kernels(p.bar_width)
        me = int(p.edge_half_length)
        ke = np.sign(np.arange(-me, me + 1)) / me
        m = max(mb, me)
        # responses at offsets -(R+1)..R+1: the outer two only serve the sub-pixel parabola
        self.n_resp = nr = 2 * R + 3
        reach = R + 1 + m
        self.offsets = np.arange(-reach, reach + 1, dtype=np.float32)   # along the normal
        M = self.offsets.size
        W = int(p.mask_width)
        self.W = W
        self.tangent = (np.arange(W, dtype=np.float32) - (W - 1) / 2.0)
        # grid columns: all (tangent, normal) pairs, tangent-major
        self.grid_n = np.tile(self.offsets, W)
        self.grid_t = np.repeat(self.tangent, M)
        self.two_sided = bool(p.two_sided)
        self.A = {}
        for fam, kernels, mk in (('edge', [ke], me),
                                 ('bar', [kb, kb_left] if self.two_sided else [kb], mb)):
            # orientation column: tangential change (last tap row minus first) weighted by the
            # window's antisymmetric (bar) or flat (edge) profile, see _angle_ok
            korient = (np.ones(2 * mk + 1) if fam == 'edge'
                       else np.sign(np.arange(-mk, mk + 1)).astype(float))
            nk = len(kernels) + 1
            A = np.zeros((W, M, nk, nr))
            c0 = m - mk                               # kernels are centred in the window
            for j in range(nr):      # builds a constant matrix once, not per site
                for i, ker in enumerate(kernels):
                    A[:, c0 + j:c0 + j + 2 * mk + 1, i, j] = ker / W
                if W >= 3:
                    A[-1, c0 + j:c0 + j + 2 * mk + 1, -1, j] = korient / (W - 1)
                    A[0, c0 + j:c0 + j + 2 * mk + 1, -1, j] -= korient / (W - 1)
            self.A[fam] = A.reshape(W * M, nk * nr).astype(np.float32)
        self.orient_gain = {'edge': 1.0, 'bar': 2.0}
        self._absoff = np.abs(np.arange(-R, R + 1, dtype=np.float32))
        self.reach = float(reach)
        self.half_w = float((W - 1) / 2.0)

    def responses(self, image, q, n, cam, family):
        """Raw responses at the sites ``q`` (N, 2, undistorted px) along the normal ``n``.

        Returns (resp (N, 2R+3), side (N, 2R+1) or None, orient (N, 2R+1) or None, inside
        (N,) bool, qd (N, 2) raw positions, nd (N, 2) raw normals or None).
        """
        if cam.distorted:
            # search along the normal of the *distorted* curve at each site
            both = cam.distort(np.vstack([q, q + n]))
            qd = both[:len(q)]
            nd = both[len(q):] - qd
            nd /= np.linalg.norm(nd, axis=1, keepdims=True)
            nx, ny = nd[:, 0:1], nd[:, 1:2]
        else:
            qd, nd = q, None
            nx, ny = (n[0], n[1]) if n.ndim == 1 else (n[:, 0:1], n[:, 1:2])
        qd32 = qd.astype(np.float32)
        nx32, ny32 = np.float32(nx), np.float32(ny)
        # sample grid: point + o * normal + t * tangent, tangent = (ny, -nx)
        mapx = qd32[:, 0:1] + self.grid_n * nx32 + self.grid_t * ny32
        mapy = qd32[:, 1:2] + self.grid_n * ny32 - self.grid_t * nx32
        h_img, w_img = image.shape
        # a site is usable only if its whole search window lies inside the image
        anx, any_ = np.abs(nx), np.abs(ny)
        ex = (self.reach * anx + self.half_w * any_).ravel()
        ey = (self.reach * any_ + self.half_w * anx).ravel()
        inside = ((qd[:, 0] >= ex) & (qd[:, 0] <= w_img - 1 - ex)
                  & (qd[:, 1] >= ey) & (qd[:, 1] <= h_img - 1 - ey))
        out = bilinear(image, mapx, mapy) @ self.A[family]
        nr = self.n_resp
        resp = out[:, :nr]
        side = None
        if family == 'bar' and self.two_sided:
            # weaker of the two centre-minus-flank contrasts: a step edge has one side ~0
            side = np.abs(out[:, nr + 1:2 * nr - 1] - out[:, 1:nr - 1])
        orient = out[:, -nr + 1:-1] if self.W >= 3 else None
        return resp, side, orient, inside, qd, nd

    def search(self, image, q, n, cam, family, polarity, cref=None, threshold=None):
        """Search the sites ``q`` (N, 2, undistorted px) along the line normal ``n`` (2,).

        Args:
            image: (H, W) uint8 image (not checked here).
            q: site positions in undistorted pixels; n: unit normal of the undistorted line
                (2,), or one per site (N, 2) when several lines are searched at once.
            cam: the :class:`~active_sfm_lines.vision.camera.Camera`.
            family: 'edge' or 'bar'; polarity: +1 or -1, the sign of the tracked contrast
                (or (N,) per site).
            cref: None, or (N,) contrasts expected at the sites (NaN: no expectation): a
                candidate must lie within [min_ratio, max_ratio] times it.
            threshold: absolute contrast threshold (default ``params.threshold``).

        Returns:
            (state, found, X, contrast): per site its state (N,) int8, raw-image positions
            (N, 2), undistorted positions (N, 2) and contrast (N,) (meaningful where state
            is GOOD).
        """
        p = self.p
        thr = p.threshold if threshold is None else threshold
        resp, side, orient, inside, qd, nd = self.responses(image, q, n, cam, family)
        R = self.R
        if np.ndim(polarity):                   # several lines at once: one sign per site
            resp = resp * np.asarray(polarity, np.float32).reshape(-1, 1)
        elif polarity < 0:
            resp = -resp
        inner = resp[:, 1:-1]                      # offsets -R..R
        strength = inner - side if side is not None else inner
        above = strength >= thr
        valid = above.copy()
        if cref is not None:
            c = np.asarray(cref, np.float32).reshape(-1, 1)
            known = np.isfinite(c)
            cc = np.where(known, c, 0.0)
            valid &= ~known | ((inner >= p.min_ratio * cc) & (inner <= p.max_ratio * cc))
        if orient is not None and p.max_site_angle > 0:
            g = self.orient_gain[family]
            tan_max = math.tan(p.max_site_angle)
            valid &= np.abs(orient) <= tan_max * g * np.abs(inner)
        # strongest valid candidate, slightly favouring the predicted position (a crossing line
        # of equal contrast a few px away must not win)
        score = inner - np.float32(p.offset_penalty) * self._absoff
        score[~valid] = -np.inf
        k = score.argmax(1)
        rows = np.arange(len(q))
        ok = valid[rows, k] & inside
        state = np.where(ok, GOOD, np.where(above.any(1), CONTRAST, THRESHOLD)).astype(np.int8)
        state[~inside] = OUTSIDE
        rc = resp[rows, k + 1]
        rm = resp[rows, k]
        rp = resp[rows, k + 2]
        den = rm - 2.0 * rc + rp
        # sub-pixel peak of the parabola through the three responses around the maximum
        delta = np.where(den < 0, 0.5 * (rm - rp) / np.where(den < 0, den, -1.0), 0.0)
        off = (k - R) + np.minimum(np.maximum(delta, -0.5), 0.5)
        if cam.distorted:
            found = qd + off[:, None] * nd
            X = cam.undistort(found)
        else:
            found = qd + off[:, None] * n
            X = found
        return state, found, X, rc

"""Moving-edge sites: the oriented contrast search along the line normal (Bouthemy, ViSP's vpMe).

At each site of a line a 1D oriented mask is correlated with the image profile along the
local line normal over +-``search_range`` pixels, averaged over ``mask_width`` taps along the
line. The strongest response of the tracked polarity that passes the absolute ``threshold``
(and, once a line is tracked, the likelihood-ratio test against the contrast found at that
place in the previous frame) is kept and refined to sub-pixel by a parabola.

Sites are given in *undistorted* pixels; with distortion they are mapped to the raw image and
searched along the normal of the distorted curve, and the found points are undistorted again.
All sites of a line are handled in single array operations: one ``cv2.remap`` and one matrix
product per line per frame.
"""

import math

import cv2
import numpy as np


class EdgeSearch:
    """Sampling grid and response matrix of the masks, shared by all lines of one tracker.

    ``params`` is the tracker's :class:`~active_sfm_lines.vision.tracker.TrackerParams`: the
    mask geometry (``search_range``, ``profile``, ``bar_width``, ``edge_half_length``,
    ``mask_width``, ``two_sided``) is fixed here; ``threshold``, ``min_ratio``,
    ``max_ratio`` and ``min_sites`` are read at each search.
    """

    def __init__(self, params):
        """Build the sampling grid and the (taps, responses) matrix of the masks once."""
        p = self.p = params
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

    def search(self, image, q, n, cam, polarity, cref=None):
        """Search the sites ``q`` (N, 2, undistorted px) along the line normal ``n`` (2,).

        Args:
            image: (H, W) uint8 image (not checked here).
            q: site positions in undistorted pixels; n: unit normal of the undistorted line.
            cam: the :class:`~active_sfm_lines.vision.camera.Camera`.
            polarity: +1 or -1, the sign of the tracked contrast.
            cref: None, or (N, 1) float32 contrasts expected at the sites (previous frame):
                a candidate must lie within [min_ratio, max_ratio] times it.

        Returns:
            None if fewer than ``max(min_sites, 2)`` sites matched, else (idx, found, X, rc):
            indices of the matched sites, their raw-image positions (M, 2), undistorted
            positions (M, 2) and contrasts (M,).
        """
        p = self.p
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
        mapx = qd32[:, 0:1] + self.grid_n * nx32 + self.grid_t * ny32
        mapy = qd32[:, 1:2] + self.grid_n * ny32 - self.grid_t * nx32
        h_img, w_img = image.shape
        # a site is usable only if its whole search window lies inside the image
        anx, any_ = np.abs(nx), np.abs(ny)
        ex = (self.reach * anx + self.half_w * any_).ravel()
        ey = (self.reach * any_ + self.half_w * anx).ravel()
        inside = ((qd[:, 0] >= ex) & (qd[:, 0] <= w_img - 1 - ex)
                  & (qd[:, 1] >= ey) & (qd[:, 1] <= h_img - 1 - ey))
        samples = cv2.remap(image, mapx, mapy, cv2.INTER_LINEAR)
        resp = samples.astype(np.float32) @ self.A
        R, nr = self.R, self.n_resp
        if self.two_sided:
            # weaker of the two centre-minus-flank contrasts: a step edge has one side ~0
            side = np.abs(resp[:, nr + 1:-1] - resp[:, 1:nr - 1])
            resp = resp[:, :nr]
        if polarity < 0:
            resp = -resp
        inner = resp[:, 1:-1]                      # offsets -R..R
        valid = (inner - side if self.two_sided else inner) >= p.threshold
        if cref is not None:
            valid &= (inner >= p.min_ratio * cref) & (inner <= p.max_ratio * cref)
        score = np.where(valid, inner, -np.inf)
        k = score.argmax(1)
        rows = np.arange(len(q))
        ok = valid[rows, k] & inside
        idx = np.flatnonzero(ok)
        if idx.size < max(p.min_sites, 2):
            return None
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
        return idx, found, X, rc

"""Line segment detection to start and re-acquire tracks: OpenCV LSD, else FLD, else Hough.

Only numpy and OpenCV (no rclpy).
"""

import cv2
import numpy as np


class SegmentDetector:
    """Full-image or ROI line segment detection: OpenCV LSD, else FLD, else Canny+Hough.

    LSD (``cv2.createLineSegmentDetector``) is back in OpenCV >= 4.5.1. If a build lacks it
    (older 4.x builds raise at detect time), ``cv2.ximgproc.createFastLineDetector`` from
    opencv-contrib is used, else a documented fallback: Canny edges (thresholds 50/150) and
    the probabilistic Hough transform (1 px, 1 deg, votes = min_length / 2, gap 3 px), whose
    segments are coarser but are only used to seed the moving-edges refinement.

    ``scale`` is LSD's own image scale (its Gaussian pyramid step; OpenCV's default 0.8) and
    ``quant`` its gradient quantization bound (default 2.0: pixels whose gradient is below
    quant / sin(22.5 deg) grey levels per px are ignored). A coarser scale (0.5) costs less
    than half as much on the same pixels and finds the long edges, which is what
    re-detection needs (the moving edges then lock them at full resolution); it also finds
    weak blurred texture (curtain folds), which a higher ``quant`` (4: 10.5 grey levels per
    px) leaves out. FLD and Hough run at full resolution whatever ``scale`` and ``quant``.
    """

    def __init__(self, scale=0.8, quant=2.0):
        """Pick the best available backend once (LSD at ``scale`` in (0, 1], ``quant`` > 0)."""
        if not 0 < scale <= 1 or not quant > 0:
            raise ValueError(f'LSD scale must be in (0, 1] and quant > 0, got {scale!r}, '
                             f'{quant!r}')
        self.scale, self.quant = float(scale), float(quant)
        self.backend = 'hough'
        self._det = None
        probe = np.zeros((32, 32), np.uint8)
        probe[8:24, 8:24] = 255
        try:
            det = cv2.createLineSegmentDetector(cv2.LSD_REFINE_STD, self.scale, 0.6,
                                                self.quant)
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

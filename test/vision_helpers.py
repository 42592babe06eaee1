"""Ground truth for the rendered test scenes (test-only; formerly in the package's renderer)."""

import numpy as np


def true_normals(segments_cam):
    """Return the unit interpretation-plane normals h = normalize(P1 x P2), shape (N, 3).

    ``segments_cam`` is (N, 2, 3) in the camera optical frame.

    Raises ValueError for a segment whose line passes through the optical centre (h undefined).
    """
    seg = np.asarray(segments_cam, dtype=float)
    if seg.ndim != 3 or seg.shape[1:] != (2, 3) or not np.all(np.isfinite(seg)):
        raise ValueError(f'segments_cam must be finite with shape (N, 2, 3), got {seg.shape}')
    h = np.cross(seg[:, 0], seg[:, 1])
    nrm = np.linalg.norm(h, axis=1)
    if np.any(nrm < 1e-12):
        raise ValueError('a segment lies on a line through the optical centre: h is undefined')
    return h / nrm[:, None]

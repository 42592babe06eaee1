"""Float twins: numpy helpers of the core for one sample at a time, on Python floats.

One odometry message is one twist: numpy's call overhead would cost more than its arithmetic,
so the estimator's odometry path (:class:`estimator.TwistBuffer`) uses these twins of
:meth:`extrinsic.Extrinsic.camera_twist` and :func:`dynamics.paper_twist`, and the scalar
kernels (:mod:`.kernels`) take their inputs through :func:`as_floats`. Same formulas as the
numpy originals, with the same constants (the paper's sign is :data:`dynamics.PAPER_SIGN`,
applied only by :func:`dynamics.paper_twist` and its twin here); test/test_kernels.py checks
the twins against the originals.
"""

import numpy as np

from .dynamics import PAPER_SIGN

_F64 = np.dtype(float)


def as_floats(x):
    """Return ``x`` as (nested) lists of Python floats; ValueError/TypeError if not numeric."""
    if type(x) is np.ndarray and x.dtype is _F64:
        return x.tolist()
    return np.asarray(x, float).tolist()


def paper_twist(v_cam, w_cam):
    """:func:`dynamics.paper_twist` for one twist given as sequences of floats; two tuples."""
    return tuple(PAPER_SIGN * x for x in v_cam), tuple(PAPER_SIGN * x for x in w_cam)


def camera_twist_map(R, t):
    """Return f(v_base, w_base) -> (v_c, w_c) as tuples: :meth:`Extrinsic.camera_twist`.

    ``R``, ``t``: the extrinsic (camera optical frame in base_link), captured now; f takes
    and returns 3-sequences of floats, one twist at a time.
    """
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = as_floats(R)
    tx, ty, tz = as_floats(t)

    def f(v, w):
        wx, wy, wz = w
        # v_b + w_b x t, then R^T (columns of R dotted)
        ax = v[0] + wy * tz - wz * ty
        ay = v[1] + wz * tx - wx * tz
        az = v[2] + wx * ty - wy * tx
        return ((r00 * ax + r10 * ay + r20 * az, r01 * ax + r11 * ay + r21 * az,
                 r02 * ax + r12 * ay + r22 * az),
                (r00 * wx + r10 * wy + r20 * wz, r01 * wx + r11 * wy + r21 * wz,
                 r02 * wx + r12 * wy + r22 * wz))
    return f


def lerp3(a, b, s):
    """(1 - s) a + s b for two 3-sequences of floats, as a tuple."""
    r = 1.0 - s
    return (r * a[0] + s * b[0], r * a[1] + s * b[1], r * a[2] + s * b[2])

"""Input checks shared by the message builders and parsers (ValueError naming the problem)."""

import math

import numpy as np
from std_msgs.msg import Header


def _check_header(header, what='header'):
    if not isinstance(header, Header):
        raise ValueError(f'{what} must be a std_msgs/Header, got {type(header).__name__}')


def _check_tol(value, name):
    value = float(value)
    if not math.isfinite(value) or value < 0.0:
        raise ValueError(f'{name} must be finite and >= 0, got {value!r}')
    return value


def _id_hint(ids, index):
    if ids is None or index >= len(ids):
        return f'index {index}'
    return f'index {index} (id {int(ids[index])})'


def _check_finite(arr, name, ids=None):
    finite = np.isfinite(arr)
    if not finite.all():
        row_ok = finite.reshape(len(arr), -1).all(axis=1)
        i = int(np.flatnonzero(~row_ok)[0])
        raise ValueError(f'{name} contains non-finite values (NaN/Inf) at {_id_hint(ids, i)}')


def _as_ids(ids):
    """Return ``ids`` as a validated ``uint32`` array of shape ``(N,)`` with unique values."""
    arr = np.asarray(ids)
    if arr.ndim != 1:
        raise ValueError(f'ids must be a 1-D sequence, got shape {arr.shape}')
    if arr.size == 0:
        return np.zeros(0, dtype=np.uint32)
    if arr.dtype.kind not in 'iu':
        raise ValueError(f'ids must be integers, got dtype {arr.dtype}')
    if arr.min() < 0 or arr.max() > np.iinfo(np.uint32).max:
        raise ValueError('ids must be in the uint32 range [0, 2**32 - 1]')
    arr = arr.astype(np.uint32)
    _check_unique_ids(arr)
    return arr


def _check_unique_ids(ids):
    uniq, counts = np.unique(ids, return_counts=True)
    if np.any(counts > 1):
        dup = uniq[counts > 1]
        raise ValueError(f'duplicate ids: {dup[:10].tolist()}')


def _as_vec3(v, name, n):
    try:
        arr = np.array(v, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f'{name} must be a numeric (N, 3) array: {exc}') from None
    if n == 0 and arr.size == 0:
        return arr.reshape(0, 3)
    if arr.shape != (n, 3):
        raise ValueError(f'{name} must have shape ({n}, 3), got {arr.shape}')
    return arr


def _as_scalar_column(v, name, n):
    try:
        arr = np.array(v, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f'{name} must be a numeric (N,) array: {exc}') from None
    if n == 0 and arr.size == 0:
        return arr.reshape(0)
    if arr.shape != (n,):
        raise ValueError(f'{name} must have shape ({n},), got {arr.shape}')
    return arr


def _unit_rows(v, name, unit_tol, ids=None):
    """Check rows of ``v`` are unit length within ``unit_tol`` and return them normalised."""
    _check_finite(v, name, ids)
    if len(v) == 0:
        return v
    with np.errstate(over='ignore'):  # huge finite components: norm inf, rejected below
        norms = np.linalg.norm(v, axis=1)
    zero = norms == 0.0
    if zero.any():
        i = int(np.flatnonzero(zero)[0])
        raise ValueError(f'{name} has a zero-norm vector at {_id_hint(ids, i)}')
    dev = np.abs(norms - 1.0)
    bad = dev > unit_tol
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(
            f'{name} is not unit length at {_id_hint(ids, i)}: |{name}| = {norms[i]:.6g}, '
            f'deviation {dev[i]:.3g} > unit_tol {unit_tol:.3g}')
    return v / norms[:, None]


def _check_depth(depth, ids):
    _check_finite(depth, 'l (depth)', ids)
    bad = ~(depth > 0.0)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(f'l (depth) must be > 0, got {depth[i]!r} at {_id_hint(ids, i)}')


def _positive(value, name):
    value = float(value)
    if not math.isfinite(value) or value <= 0.0:
        raise ValueError(f'{name} must be finite and > 0, got {value!r}')
    return value

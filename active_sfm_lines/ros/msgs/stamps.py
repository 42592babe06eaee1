"""builtin_interfaces/Time <-> seconds."""

import math

from builtin_interfaces.msg import Time


_INT32_MIN = -2 ** 31
_INT32_MAX = 2 ** 31 - 1
_NSEC_PER_SEC = 1_000_000_000


def stamp_to_sec(stamp):
    """Convert a builtin_interfaces/Time to float seconds ``sec + nanosec * 1e-9``.

    Note that float64 has ~0.2 us resolution at current epoch times.

    :raises ValueError: if ``nanosec`` is outside ``[0, 1e9)``.
    """
    sec, nsec = int(stamp.sec), int(stamp.nanosec)
    if not 0 <= nsec < _NSEC_PER_SEC:
        raise ValueError(f'stamp nanosec {nsec} outside [0, 1e9)')
    return sec + nsec * 1e-9


def sec_to_stamp(t):
    """Convert float seconds to a builtin_interfaces/Time.

    ``sec = floor(t)`` and ``nanosec`` is the rounded fractional part, always in
    ``[0, 1e9)`` (so ``-0.25`` becomes ``sec=-1, nanosec=750000000``); a fraction rounding
    up to 1e9 ns carries into ``sec``.

    :raises ValueError: if ``t`` is non-finite or ``sec`` does not fit in int32.
    """
    t = float(t)
    if not math.isfinite(t):
        raise ValueError(f'time {t!r} is not finite')
    sec = math.floor(t)
    nsec = int(round((t - sec) * _NSEC_PER_SEC))
    if nsec >= _NSEC_PER_SEC:
        sec += 1
        nsec -= _NSEC_PER_SEC
    if not _INT32_MIN <= sec <= _INT32_MAX:
        raise ValueError(f'time {t!r} s out of the int32 seconds range')
    return Time(sec=int(sec), nanosec=int(nsec))

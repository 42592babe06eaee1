"""The time rules of stamped input, ROS-free: one code path for the nodes and the replay.

A :class:`TimeGate` sits in front of a consumer of stamped streams (the estimator's
odometry and normals, the controller's inputs) and decides, per message, before the
consumer sees it:

* **future**: a stamp more than ``max_future`` seconds ahead of the reference is dropped
  (:class:`FutureStamp`, a ValueError) and never becomes the stream's previous stamp. The
  reference is the node's clock when it has one (``now``); offline (a replay has no clock)
  and while a simulated clock has not started, it is the newest stamp accepted on the
  *other* streams (none yet: no check).
* **time went back**: a stamp more than ``max_backward`` seconds before the newest one
  accepted on its own stream, confirmed by the next message (of any stream) being back
  too, means time started over (a bag played again, a simulated clock reset, a driver
  restarted): :meth:`check` returns True, the caller resets its state (buffers and tracks)
  and :meth:`reset` the gate, and the message is taken as the first of the new time line.
  The first such message is held back (:class:`BackwardStamp`: the consumer drops it for
  now, the gate keeps its ``payload`` in :attr:`held`): a single stray old stamp between
  good ones is an outlier, and must not wipe every track; once confirmed, the consumer
  resets and feeds the held message first, so that nothing of the new time line is lost
  (a bag played twice gives the same estimates twice). A clock that jumps back
  (rclpy's jump callbacks under ``use_sim_time``) is :meth:`clock_jumped`: a reset is due
  at once if the newest stamps are more than ``max_backward`` ahead of the new time (not
  when the stamps already started over).
* anything else passes: a small reordering (a stamp not after the previous one, but within
  ``max_backward``) is left to the consumer, which drops it as before.

The gate never changes what an undisturbed stream gives: in order, with stamps near the
clock, every message passes untouched.
"""

import math

#: defaults of the nodes' ``max_future`` and ``max_backward`` parameters (s)
MAX_FUTURE = 1.0
MAX_BACKWARD = 1.0


class FutureStamp(ValueError):
    """A stamp too far ahead of the reference: the message is dropped."""


class BackwardStamp(ValueError):
    """A stamp far behind its stream, not (yet) confirmed by the next one: dropped."""


class TimeGate:
    """Future-stamp and time-went-back rules over named streams (see the module docstring)."""

    def __init__(self, streams=('odometry', 'normals'), max_future=MAX_FUTURE,
                 max_backward=MAX_BACKWARD):
        """``streams``: the stream names; thresholds in seconds (finite, > 0)."""
        self.streams = tuple(streams)
        self.max_future = self.max_backward = None
        self.set_params(max_future=max_future, max_backward=max_backward)
        self.newest = dict.fromkeys(self.streams)
        self.confirm = 2             # consecutive messages back in time that make a reset
        self._back = 0               # consecutive messages back in time so far
        self.held = None             # (stream, t, payload) of the first of them
        self.resets = 0              # time went back: resets asked for
        self.future = 0              # future stamps dropped
        self.last_event = None       # one line about the last reset

    def set_params(self, max_future=None, max_backward=None):
        """Change the thresholds; ValueError (and no change) if one is not finite and > 0."""
        for name, v in (('max_future', max_future), ('max_backward', max_backward)):
            if v is not None and not (math.isfinite(v) and v > 0):
                raise ValueError(f'{name} must be finite and > 0, got {v}')
        if max_future is not None:
            self.max_future = float(max_future)
        if max_backward is not None:
            self.max_backward = float(max_backward)

    def reference(self, stream, now=None):
        """Return the stamp ``stream`` is judged against: ``now``, else the other streams'."""
        if now is not None:
            return float(now)
        others = [t for s, t in self.newest.items() if s != stream and t is not None]
        return max(others) if others else None

    def check(self, stream, t, now=None, payload=None):
        """Judge a message of ``stream`` stamped ``t``; True if time went back (reset due).

        ``now``: the node's clock (s), or None offline / before a simulated clock started.
        Raises :class:`FutureStamp` for a stamp more than ``max_future`` ahead of the
        reference, :class:`BackwardStamp` for the first message back in time (``payload``
        kept in :attr:`held` until the next message confirms or clears it). On True, the
        held message (if any) is the first of the new time line. A non-finite stamp passes
        (the consumer names it).
        """
        t = float(t)
        if not math.isfinite(t):
            return False
        ref = self.reference(stream, now)
        if ref is not None and t - ref > self.max_future:
            self.future += 1
            what = 'the clock' if now is not None else 'the newest stamp of the other input'
            raise FutureStamp(f'{stream} stamp {t:.6f} is {t - ref:.3f} s ahead of {what} '
                              f'({ref:.6f}; max_future {self.max_future:g} s): dropped')
        prev = self.newest[stream]
        if prev is not None and prev - t > self.max_backward:
            self._back += 1
            what = (f'{stream} stamp {t:.6f} is {prev - t:.3f} s before the previous one '
                    f'({prev:.6f}; max_backward {self.max_backward:g} s)')
            if self._back < self.confirm:
                self.held = (stream, t, payload)
                raise BackwardStamp(f'{what}: held back (time went back if the next message '
                                    'confirms it, else dropped)')
            self._back = 0
            self.resets += 1
            self.last_event = f'{what}: time went back'
            return True
        self._back = 0
        self.held = None
        return False

    def accepted(self, stream, t):
        """Record that the consumer took a message of ``stream`` stamped ``t``."""
        t = float(t)
        prev = self.newest[stream]
        if prev is None or t > prev:
            self.newest[stream] = t

    def clock_jumped(self, now):
        """Return True if a reset is due after the clock jumped back to ``now`` (module doc)."""
        stamps = [t for t in self.newest.values() if t is not None]
        if not stamps or max(stamps) - float(now) <= self.max_backward:
            return False
        self.resets += 1
        self.last_event = (f'the clock went back to {float(now):.6f}, '
                           f'{max(stamps) - float(now):.3f} s before the newest stamp '
                           f'({max(stamps):.6f}; max_backward {self.max_backward:g} s)')
        return True

    def reset(self):
        """Forget the newest stamps (after the consumer reset its state)."""
        self.newest = dict.fromkeys(self.streams)
        self._back = 0
        self.held = None

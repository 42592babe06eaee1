"""Up-front checks of command-line arguments, and interrupts, for ``active-sfm-lines``.

Every command checks its arguments, its output paths and the memory it would need *before*
any work starts (:class:`UsageError`, printed as one line, exit status 2):

* :func:`number`: a finite number in a range;
* :func:`writable_dir`, :func:`writable_file`: the directory (or the file's directory), or
  its nearest existing ancestor, accepts a new file -- probed by creating and removing one,
  so permissions, read-only file systems and a regular file in the path are all caught, for
  root too;
* :func:`check_memory`: a size estimate against the memory available (``would need 2.1 TiB,
  this machine has 22.3 GiB available``).

Interrupts: :func:`interrupt_in` finds a KeyboardInterrupt that C code turned into another
exception (pybind11 reports a KeyboardInterrupt raised in a Python callback of a C++ function,
e.g. a message constructor called by ``rclpy.serialization.deserialize_message``, as
``TypeError: Unable to convert function return value``, the interrupt as its cause);
:class:`DeferredSignals` turns SIGINT/SIGTERM into a flag checked at safe points;
:func:`unraisable_after_interrupt` keeps the one line of an interrupted command one line.
"""

import math
import os
import signal
import sys
import tempfile
import threading
import time

__all__ = ['UsageError', 'number', 'integer', 'writable_dir', 'writable_file',
           'available_memory', 'format_bytes', 'check_memory', 'interrupt_in',
           'console_sigint', 'signal_of', 'DeferredSignals', 'unraisable_after_interrupt']


class UsageError(ValueError):
    """A bad argument or an unusable output path, found before any work started."""


def number(name, v, lo=None, hi=None, lo_open=False, hi_open=False):
    """Return ``v`` if it is a finite number in [lo, hi] (open ends on request)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise UsageError(f'{name} must be a finite number, got {v!r}')
    if lo is not None and (v <= lo if lo_open else v < lo):
        raise UsageError(f"{name} must be {'>' if lo_open else '>='} {lo:g}, got {v:g}")
    if hi is not None and (v >= hi if hi_open else v > hi):
        raise UsageError(f"{name} must be {'<' if hi_open else '<='} {hi:g}, got {v:g}")
    return v


def integer(name, v, lo, hi):
    """Return ``v`` if it is an integer in [lo, hi]."""
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise UsageError(f'{name} must be an integer in [{lo}, {hi}], got {v!r}')
    return v


def _reason(exc):
    return exc.strerror or ' '.join(str(exc).split()) or type(exc).__name__


def _probe(directory, what, target):
    """Create and remove a file in the existing ``directory``; UsageError if that fails."""
    try:
        fd, tmp = tempfile.mkstemp(prefix='.active-sfm-lines-probe-', dir=directory)
    except OSError as exc:
        where = '' if os.path.abspath(directory) == os.path.abspath(target) else \
            f' (creating {target} needs it)'
        raise UsageError(f'{what}: cannot write into {directory}{where}: '
                         f'{_reason(exc)}') from None
    os.close(fd)
    os.unlink(tmp)


def _existing_ancestor(path):
    """Return the nearest existing ancestor of ``path`` (``path`` itself if it exists)."""
    p = os.path.abspath(path)
    while not os.path.lexists(p):
        parent = os.path.dirname(p)
        if parent == p:
            break
        p = parent
    return p


def writable_dir(path, what):
    """Check that ``path`` is, or can be created as, a directory that accepts files."""
    path = os.path.abspath(os.fspath(path))
    anc = _existing_ancestor(path)
    if not os.path.isdir(anc):
        kind = 'is not a directory' if anc != path else 'exists and is not a directory'
        raise UsageError(f'{what}: {anc} {kind}' + ('' if anc == path else
                                                    f'; cannot create {path}'))
    _probe(anc, what, path)
    return path


def writable_file(path, what):
    """Check that the file ``path`` can be written (replaced atomically in its directory)."""
    path = os.path.abspath(os.fspath(path))
    if os.path.isdir(path):
        raise UsageError(f'{what}: {path} is a directory')
    writable_dir(os.path.dirname(path), what)
    return path


def available_memory():
    """Bytes of memory available to a new allocation (MemAvailable), or None if unknown."""
    try:
        with open('/proc/meminfo') as f:
            for line in f:
                if line.startswith('MemAvailable:'):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf('SC_AVPHYS_PAGES') * os.sysconf('SC_PAGE_SIZE')
    except (ValueError, OSError, AttributeError):
        return None


def format_bytes(n):
    """``2.1 TiB``-style size."""
    n = float(n)
    for unit in ('B', 'KiB', 'MiB', 'GiB', 'TiB', 'PiB', 'EiB'):
        if n < 1024 or unit == 'EiB':
            return f'{n:.0f} {unit}' if unit == 'B' else f'{n:.1f} {unit}'
        n /= 1024
    raise AssertionError('unreachable')


def check_memory(need, what, hint='', available=None):
    """Refuse (UsageError) a job whose estimated memory ``need`` exceeds what is available."""
    avail = available_memory() if available is None else available
    if avail is not None and need > avail:
        raise UsageError(f'{what} would need {format_bytes(need)} of memory, this machine has '
                         f'{format_bytes(avail)} available' + (f'; {hint}' if hint else ''))
    return need


def interrupt_in(exc):
    """Return the KeyboardInterrupt ``exc`` is or was caused by (C++ wrapping), else None."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return exc
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return None


_RAISED = []
#: seconds after a Ctrl-C during which a further one is ignored (:func:`console_sigint`)
GRACE = 3.0


def console_sigint(signum, frame):
    """SIGINT handler of the command-line process: KeyboardInterrupt, as Python's own.

    Except within :data:`GRACE` s of the previous one: a second Ctrl-C then cannot cut
    short the cleanup the first one started (removing a temporary output, closing a bag,
    shutting rclpy down) and leave half of it behind. After that a Ctrl-C raises again,
    should the first KeyboardInterrupt have been swallowed by some library.
    """
    now = time.monotonic()
    if _RAISED and now - _RAISED[-1] < GRACE:
        return
    _RAISED.append(now)
    raise KeyboardInterrupt


def unraisable_after_interrupt(unraisable, previous=None):
    """``sys.unraisablehook`` of the command-line process: drop a half-built object's __del__.

    A Ctrl-C can land inside a library's ``__init__`` and leave an object without the
    attributes its ``__del__`` reads (seen: rclpy's ``RcutilsLogger``, interrupted between
    ``self.name = name`` and ``self.logger_sublogger_namepair = None``, printed "Exception
    ignored in ... AttributeError" and a traceback after the command's one line). Only an
    AttributeError from a ``__del__`` after a Ctrl-C (:func:`console_sigint`) is dropped;
    everything else goes to ``previous`` (default: Python's own hook).
    """
    obj = getattr(unraisable, 'object', None)
    if (_RAISED and issubclass(unraisable.exc_type, AttributeError)
            and getattr(obj, '__name__', None) == '__del__'):
        return
    (previous or sys.__unraisablehook__)(unraisable)


def signal_of(exc):
    """Return the signal a ``KeyboardInterrupt(signum)`` carries, else SIGINT."""
    ki = interrupt_in(exc)
    if ki is not None and ki.args and isinstance(ki.args[0], int) and \
            not isinstance(ki.args[0], bool):
        return ki.args[0]
    return signal.SIGINT


class DeferredSignals:
    """Within the block, SIGINT and SIGTERM set :attr:`signum` instead of raising.

    The code checks :attr:`signum` (or calls :meth:`check`) at points where stopping is
    safe. With ``redeliver``, a signal caught in the block is handed to the handler that
    was in place before, once the block is over: a critical section (closing and renaming
    a bag, removing a temporary directory) finishes, then the interrupt happens as it would
    have (KeyboardInterrupt, or an enclosing block's flag). Outside the main thread
    (signals cannot be handled there) it does nothing.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self, redeliver=False):
        """Nothing caught yet."""
        self.signum = None
        self.redeliver = redeliver
        self._old = None

    def _handler(self, signum, frame):
        if self.signum is None:
            self.signum = signum

    def __enter__(self):
        """Install the flag handlers (main thread only)."""
        if threading.current_thread() is threading.main_thread():
            self._old = {s: signal.signal(s, self._handler) for s in self.SIGNALS}
        return self

    def check(self):
        """Raise ``KeyboardInterrupt(signum)`` if a signal arrived."""
        if self.signum is not None:
            raise KeyboardInterrupt(self.signum)

    def __exit__(self, exc_type, exc, tb):
        """Restore the previous handlers; with ``redeliver``, hand them the signal."""
        old, self._old = self._old, None
        for s, h in (old or {}).items():
            signal.signal(s, h)
        if self.redeliver and old and self.signum is not None and exc_type is None:
            h = old[self.signum]
            if callable(h):
                h(self.signum, None)
            elif h == signal.SIG_DFL:
                raise KeyboardInterrupt(self.signum)
        return False

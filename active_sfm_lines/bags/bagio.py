"""Reading and writing rosbag2 bags through the pure-Python ``rosbags`` library.

rosbag2 itself is not installable from PyPI, so recording, offline replay and live replay go
through this module. It needs no ROS context (no ``rclpy.init``): messages are (de)serialized
with :mod:`rclpy.serialization`, which yields exactly the CDR bytes rosbag2 stores.

Writing::

    with BagWriter('run1', storage='mcap') as bag:          # or storage='sqlite3'
        bag.add_topic('odom', 'nav_msgs/msg/Odometry')
        bag.write('odom', stamp_ns, odom_msg)               # rclpy message or CDR bytes

The bag is written into a hidden temporary sibling directory and renamed to ``path`` only when
the ``with`` block ends without an exception; on any exception (``KeyboardInterrupt``
included) the temporary directory is removed, so no half-written bag is left behind. The
result is a standard rosbag2 directory (``metadata.yaml`` version 9, as ROS 2 Jazzy writes it,
plus one ``.mcap`` or ``.db3`` file) that ``ros2 bag info`` and ``ros2 bag play`` accept.

Reading::

    with BagReader('run1', remap={'/robot/odom': 'odom'}) as bag:
        bag.require({'odom': 'nav_msgs/msg/Odometry'})     # BagTopicError if absent/mistyped
        for topic, stamp_ns, msg in bag.messages(['odom']):
            ...

Topic names are compared in fully qualified form: ``odom`` and ``/odom`` name the same topic
(rosbag2 records fully qualified names, the package's nodes use relative ones). When
:meth:`BagReader.messages` is given topic names, it yields each message under the name the
caller asked for.

Every problem with the input bag (not a bag, truncated, corrupt, unknown message type) raises
:class:`BagError`, a :class:`ValueError` with a one-line message meant to be printed as is.
"""

import os
from pathlib import Path
import shutil
import tempfile
import time

from ..guards import DeferredSignals, interrupt_in
from ..ros import msgtypes

__all__ = [
    'BagError', 'BagTopicError', 'BagExistsError',
    'BagWriter', 'BagReader',
    'STORAGES', 'METADATA_VERSION', 'FLUSH_PERIOD',
    'message_class', 'partial_hint',
]

#: Storage plugins accepted by :class:`BagWriter`.
STORAGES = ('mcap', 'sqlite3')
#: rosbag2 metadata version written (the one ROS 2 Jazzy's rosbag2 writes).
METADATA_VERSION = 9
#: Recorders write what they received to the file at least this often (s): see
#: :meth:`BagWriter.flush`.
FLUSH_PERIOD = 0.5


_TYPESTORE = None


class BagError(ValueError):
    """The input bag is unusable: not a bag, truncated, corrupt, or an unknown type."""


class BagTopicError(BagError):
    """A required topic is missing from the bag or has another message type."""


class BagExistsError(ValueError):
    """The output path exists and overwriting it was not requested (or is not safe)."""


# --------------------------------------------------------------------------------------------
# Helpers
# --------------------------------------------------------------------------------------------

def _typestore():
    global _TYPESTORE
    if _TYPESTORE is None:
        from rosbags.typesys import get_typestore, Stores
        _TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
    return _TYPESTORE


def _fq(name):
    """Return the fully qualified form of a topic name (leading ``/``)."""
    if not isinstance(name, str) or not name.strip('/'):
        raise ValueError(f'invalid topic name {name!r}')
    return name if name.startswith('/') else '/' + name


def message_class(msgtype):
    """Return the rclpy message class for ``pkg/msg/Name``; :class:`BagError` if unavailable."""
    try:
        return msgtypes.message_class(msgtype)
    except msgtypes.MessageTypeError as exc:
        raise BagError(str(exc)) from None


def _one_line(exc):
    text = ' '.join(str(exc).split())
    return text or type(exc).__name__


def _qos_list(qos):
    """Convert rclpy QoSProfile(s) (default: reliable, volatile, keep last 10) for rosbags.

    A list of rosbags ``Qos`` (as read from a bag) is taken as it is.
    """
    from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness,
                                    QosReliability, QosTime)

    if isinstance(qos, (list, tuple)) and qos and all(isinstance(p, Qos) for p in qos):
        return list(qos)
    from rclpy.qos import QoSProfile
    if qos is None:
        qos = QoSProfile(depth=10)
    profiles = [qos] if isinstance(qos, QoSProfile) else list(qos)

    def qtime(duration):
        ns = int(duration.nanoseconds)
        return QosTime(ns // 1_000_000_000, ns % 1_000_000_000)

    out = []
    for p in profiles:
        if not isinstance(p, QoSProfile):
            raise TypeError(f'qos must be an rclpy QoSProfile, got {type(p).__name__}')
        out.append(Qos(
            QosHistory(int(p.history)), int(p.depth),
            QosReliability(int(p.reliability)), QosDurability(int(p.durability)),
            qtime(p.deadline), qtime(p.lifespan),
            QosLiveliness(int(p.liveliness)), qtime(p.liveliness_lease_duration),
            bool(p.avoid_ros_namespace_conventions)))
    return out


# --------------------------------------------------------------------------------------------
# Writer
# --------------------------------------------------------------------------------------------

class BagWriter:
    """Write a rosbag2 bag atomically (temporary sibling directory, renamed on success).

    :param path: output bag directory; must not exist unless ``overwrite``.
    :param storage: ``'mcap'`` (default) or ``'sqlite3'``.
    :param overwrite: replace an existing bag (or empty directory) at ``path``. A non-empty
        directory that is not a bag (no ``metadata.yaml``) is never deleted.
    :param custom_data: optional ``{str: str}`` stored in the metadata ``custom_data``.
    :param flush_period: seconds, or None. Crash safety for recorders: no message stays
        only in memory longer than this (plus the time to the next :meth:`write` or
        :meth:`flush_due`); see :meth:`flush`. None: rosbags' own buffering (MCAP chunks of
        1 MiB, one sqlite3 transaction), fastest for bags written in one go.
    :raises BagExistsError: ``path`` exists and ``overwrite`` is false, or it is not safe
        to replace.

    A writer killed before :meth:`close` (SIGKILL, power loss) leaves its temporary
    directory ``.<name>.<random>.partial`` next to ``path``: what was flushed can be
    recovered with ``active-sfm-lines bag repair`` (:mod:`.repair`).
    """

    def __init__(self, path, storage='mcap', overwrite=False, custom_data=None,
                 flush_period=None):
        if flush_period is not None and not flush_period > 0:
            raise ValueError(f'flush_period must be > 0 or None, got {flush_period!r}')
        self.flush_period = flush_period
        self._pending_since = None
        self.flushes = 0
        if storage not in STORAGES:
            raise ValueError(f'unknown storage {storage!r}: expected one of {STORAGES}')
        self.path = Path(os.path.abspath(os.fspath(path)))
        if not self.path.name:
            raise ValueError(f'invalid bag path {os.fspath(path)!r}')
        self.storage = storage
        self.overwrite = bool(overwrite)
        self.custom_data = dict(custom_data or {})
        for key, value in self.custom_data.items():
            if not isinstance(key, str) or not isinstance(value, str):
                raise TypeError('custom_data must map str to str')
        self._check_target()
        self._tmpdir = None
        self._writer = None
        self._conns = {}
        self._types = {}
        self._closed = False
        self.message_count = 0

    # -- target handling -----------------------------------------------------------------

    def _check_target(self):
        path = self.path
        if not (path.exists() or path.is_symlink()):
            return
        if not self.overwrite:
            raise BagExistsError(f'output {path} already exists (use overwrite to replace it)')
        if path.is_symlink() or not path.is_dir():
            raise BagExistsError(f'output {path} exists and is not a directory; not replacing it')
        if any(path.iterdir()) and not (path / 'metadata.yaml').is_file():
            raise BagExistsError(
                f'output {path} is a non-empty directory without metadata.yaml (not a bag); '
                'not replacing it')

    # -- life cycle ----------------------------------------------------------------------

    def open(self):
        """Create the temporary bag; called by ``with``."""
        from rosbags.rosbag2 import StoragePlugin, Writer

        if self._writer is not None or self._closed:
            raise RuntimeError('BagWriter can be opened only once')
        self._check_target()
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._tmpdir = Path(tempfile.mkdtemp(prefix=f'.{self.path.name}.', suffix='.partial',
                                             dir=self.path.parent))
        try:
            plugin = StoragePlugin.MCAP if self.storage == 'mcap' else StoragePlugin.SQLITE3
            writer = Writer(self._tmpdir / self.path.name, version=METADATA_VERSION,
                            storage_plugin=plugin)
            for key, value in self.custom_data.items():
                writer.set_custom_data(key, value)
            writer.open()
            if self.flush_period is not None:
                # the file starts valid (header on disk); fails here if rosbags changed
                _flusher(writer.storage)()
        except BaseException:
            self._remove_tmp()
            raise
        self._writer = writer
        return self

    def flush(self):
        """Put every message written so far into the file (and to the OS, not fsync).

        MCAP: the pending chunk is closed (a complete chunk record with its message
        indexes, as rosbags writes one every 1 MiB) and the file buffer flushed; sqlite3:
        the transaction is committed. A process killed after this loses none of these
        messages; ``bag repair`` reads them back.
        """
        if self._writer is None:
            raise RuntimeError('BagWriter is not open')
        _flusher(self._writer.storage)()
        self._pending_since = None
        self.flushes += 1

    def flush_due(self):
        """:meth:`flush` if a message has waited ``flush_period`` or longer (for timers)."""
        if (self._writer is not None and self.flush_period is not None
                and self._pending_since is not None
                and time.monotonic() - self._pending_since >= self.flush_period):
            self.flush()

    def close(self):
        """Finish the bag and move it to ``path``; on failure nothing is left behind.

        SIGINT/SIGTERM are held until the bag is installed and the temporary directory
        removed (:class:`guards.DeferredSignals`), then delivered: an interrupt cannot
        leave a half-renamed bag or an empty ``.partial`` directory.
        """
        if self._writer is None:
            raise RuntimeError('BagWriter is not open')
        writer, self._writer = self._writer, None
        self._closed = True
        with DeferredSignals(redeliver=True):
            try:
                writer.close()
                self._install(self._tmpdir / self.path.name)
            except BaseException:
                try:
                    writer.abort()
                except Exception:
                    pass
                raise
            finally:
                self._remove_tmp()

    def abort(self):
        """Discard the bag being written (idempotent; signals held as in :meth:`close`)."""
        writer, self._writer = self._writer, None
        self._closed = True
        with DeferredSignals(redeliver=True):
            if writer is not None:
                try:
                    writer.abort()
                except Exception:
                    pass
            self._remove_tmp()

    def _install(self, built):
        path = self.path
        old = None
        if path.exists() or path.is_symlink():
            self._check_target()   # raises unless overwrite and safe
            old = self._tmpdir / '.replaced'
            os.rename(path, old)
        try:
            os.rename(built, path)
        except BaseException:
            if old is not None:
                os.rename(old, path)
            raise

    def _remove_tmp(self):
        tmp, self._tmpdir = self._tmpdir, None
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)

    def __enter__(self):
        return self.open()

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.close()
        else:
            self.abort()
        return False

    # -- content -------------------------------------------------------------------------

    def add_topic(self, name, msgtype, qos=None):
        """Declare a topic; returns its fully qualified name.

        :param name: topic name, ``odom`` or ``/odom`` (stored fully qualified).
        :param msgtype: ``pkg/msg/Name``, e.g. ``nav_msgs/msg/Odometry``.
        :param qos: offered QoS recorded in the metadata (rclpy ``QoSProfile`` or a list of
            them); default reliable, volatile, keep last 10. ``ros2 bag play`` uses it.
        :raises ValueError: bad name or type, topic already declared, type unknown to the
            ROS 2 Jazzy typestore of rosbags.
        """
        if self._writer is None:
            raise RuntimeError('BagWriter is not open (use it as a context manager)')
        topic = _fq(name)
        msgtypes.check_msgtype(msgtype)
        if topic in self._conns:
            raise ValueError(f'topic {topic} already added (type {self._types[topic]})')
        store = _typestore()
        if msgtype not in store.fielddefs:
            raise ValueError(f'message type {msgtype!r} is unknown to the rosbags ROS 2 Jazzy '
                             'typestore; cannot record it')
        self._conns[topic] = self._writer.add_connection(
            topic, msgtype, typestore=store, serialization_format='cdr',
            offered_qos_profiles=_qos_list(qos))
        self._types[topic] = msgtype
        return topic

    def write(self, topic, stamp_ns, msg):
        """Write one message.

        :param topic: a topic name; an undeclared topic is added on the fly when ``msg`` is
            an rclpy message (type taken from it, default QoS).
        :param stamp_ns: receive/log time in integer nanoseconds (>= 0).
        :param msg: rclpy message object of the topic's type, or its CDR bytes.
        """
        if self._writer is None:
            raise RuntimeError('BagWriter is not open (use it as a context manager)')
        if isinstance(stamp_ns, bool) or not hasattr(stamp_ns, '__index__'):
            raise TypeError(f'stamp_ns must be an integer, got {type(stamp_ns).__name__}')
        stamp_ns = int(stamp_ns)
        if not 0 <= stamp_ns < 2 ** 63:
            raise ValueError(f'stamp_ns out of range: {stamp_ns}')
        name = _fq(topic)
        if isinstance(msg, (bytes, bytearray, memoryview)):
            if name not in self._conns:
                raise ValueError(f'topic {name} not added; raw bytes need add_topic() first')
            data = bytes(msg)
        else:
            msgtype = msgtypes.msgtype_of(msg)
            if name not in self._conns:
                self.add_topic(name, msgtype)
            elif msgtype != self._types[name]:
                raise ValueError(
                    f'topic {name} has type {self._types[name]}, got a {msgtype} message')
            from rclpy.serialization import serialize_message
            data = serialize_message(msg)
        self._writer.write(self._conns[name], stamp_ns, data)
        self.message_count += 1
        if self.flush_period is not None:
            if self._pending_since is None:
                self._pending_since = time.monotonic()
            else:
                self.flush_due()


def _flusher(storage):
    """Return a function writing ``storage``'s buffered messages to its file.

    Uses the rosbags storage writers' own API: ``McapWriter.close_chunk`` (what rosbags
    calls when a chunk reaches 1 MiB) and its file object, ``Sqlite3Writer.conn``.
    """
    if hasattr(storage, 'close_chunk') and hasattr(storage, 'chunk') and \
            hasattr(storage, 'bio'):
        def flush_mcap():
            if storage.chunk.msgs:          # a chunk with messages (not only schemas)
                storage.close_chunk()
            storage.bio.flush()
        return flush_mcap
    if hasattr(storage, 'conn'):
        return storage.conn.commit
    raise RuntimeError(f'cannot flush a {type(storage).__name__} (rosbags version '
                       'without McapWriter.close_chunk / Sqlite3Writer.conn)')


# --------------------------------------------------------------------------------------------
# Reader
# --------------------------------------------------------------------------------------------

def _partial_root(path):
    """Return the ``.<name>.<random>.partial`` directory ``path`` is (in), or None."""
    p = Path(os.path.abspath(os.fspath(path)))
    for q in (p, *p.parents):
        if q.name.startswith('.') and q.name.endswith('.partial'):
            return q
    return None


def _mcap_file(path):
    """Tell whether ``path`` is an .mcap file or a directory holding one."""
    p = Path(path)
    return (p.suffix == '.mcap' and p.is_file()) or (p.is_dir() and any(p.glob('*.mcap')))


def partial_hint(path):
    """If ``path`` is (in, or next to) an unfinished recording, say to run ``bag repair``.

    A recorder writes into a hidden ``.<name>.<random>.partial`` directory renamed to
    ``<name>`` when it closes the bag; one that was killed leaves it behind.
    """
    p = Path(os.path.abspath(os.fspath(path)))
    root = _partial_root(p)
    if root is not None:
        if (p.is_dir() and (p / 'metadata.yaml').is_file()) or \
                (p.is_file() and (p.parent / 'metadata.yaml').is_file()):
            return None       # a finished bag inside a replay's temporary output
        return (f'{root} is an unfinished recording (its recorder died, or is still running): run '
                f'`active-sfm-lines bag repair {root}` to recover it')
    if not p.exists() and p.parent.is_dir():
        crashed = sorted(p.parent.glob(f'.{p.name}.*.partial'))
        if crashed:
            return (f'an unfinished recording of it is next to it: run `active-sfm-lines '
                    f'bag repair {crashed[-1]}`')
    return None


class _Topic:
    __slots__ = ('bag_name', 'name', 'msgtype', 'count', 'connections')

    def __init__(self, bag_name, name, msgtype, count, connections):
        self.bag_name = bag_name
        self.name = name
        self.msgtype = msgtype
        self.count = count
        self.connections = connections


class BagReader:
    """Read a rosbag2 bag (directory with ``metadata.yaml``, or a bare ``.mcap``/``.db3``).

    The bag is opened by the constructor, so problems surface there as :class:`BagError`.
    Use it as a context manager (or call :meth:`close`).

    :param path: bag directory or storage file.
    :param remap: optional ``{bag_topic: name}``; the bag topic is then seen (in
        :meth:`topics`, :meth:`messages`, :meth:`require`) under ``name`` only.
    """

    def __init__(self, path, remap=None):
        self.path = Path(os.fspath(path))
        self._remap = {}
        for src, dst in (remap or {}).items():
            self._remap[_fq(src)] = dst
            _fq(dst)
        self._reader = None
        self._open()

    # -- opening -------------------------------------------------------------------------

    def _fail(self, what):
        return BagError(f'cannot read bag {self.path}: {what}')

    def _open(self):
        from rosbags.rosbag2 import Reader

        path = self.path
        hint = partial_hint(path)
        if not path.exists():
            raise self._fail('no such file or directory' + (f'; {hint}' if hint else ''))
        if hint:
            raise self._fail(hint)
        if path.is_dir() and not (path / 'metadata.yaml').is_file():
            raise self._fail('not a rosbag2 bag (no metadata.yaml)')
        try:
            reader = Reader(path)
            reader.open()
        except Exception as exc:
            ki = interrupt_in(exc)
            if ki is not None:
                raise ki
            repair = (f'; if it is a recording that was cut short, `active-sfm-lines bag '
                      f'repair {path}` recovers what it can' if _mcap_file(path) else '')
            raise self._fail(f'truncated or corrupt ({_one_line(exc)}){repair}') from exc
        self._reader = reader
        try:
            self._index()
        except BaseException:
            self.close()
            raise

    def _index(self):
        groups = {}
        for conn in self._reader.connections:
            groups.setdefault(conn.topic, []).append(conn)
        self._topics = []
        seen = {}
        for bag_name, conns in groups.items():
            types = sorted({c.msgtype for c in conns})
            name = self._remap.get(_fq(bag_name), bag_name)
            key = _fq(name)
            if key in seen:
                raise BagTopicError(
                    f'bag {self.path}: topics {seen[key]} and {bag_name} both map to {name} '
                    f'(remap {self._remap_text() or "none"})')
            seen[key] = bag_name
            self._topics.append(_Topic(bag_name, name, ' | '.join(types),
                                       sum(c.msgcount for c in conns), conns))

    def close(self):
        """Close the bag (idempotent)."""
        reader, self._reader = self._reader, None
        if reader is not None:
            try:
                reader.close()
            except Exception:
                pass

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        self.close()
        return False

    def _check_open(self):
        if self._reader is None:
            raise RuntimeError(f'bag {self.path} is closed')

    # -- metadata ------------------------------------------------------------------------

    @property
    def message_count(self):
        """Total number of messages (from the bag's metadata)."""
        self._check_open()
        return int(self._reader.message_count)

    @property
    def start_ns(self):
        """Timestamp of the first message in ns (``None`` for an empty bag)."""
        self._check_open()
        return int(self._reader.start_time) if self.message_count else None

    @property
    def end_ns(self):
        """Timestamp of the last message in ns (``None`` for an empty bag)."""
        self._check_open()
        return int(self._reader.end_time) - 1 if self.message_count else None

    @property
    def duration_ns(self):
        """Last minus first message timestamp in ns, as ``ros2 bag info`` shows (0 if empty)."""
        return self.end_ns - self.start_ns if self.message_count else 0

    def topics(self):
        """Return ``{topic: msgtype}`` (remapped names; ``a | b`` if a topic has two types)."""
        self._check_open()
        return {t.name: t.msgtype for t in self._topics}

    def message_counts(self):
        """Return ``{topic: number of messages}`` (remapped names)."""
        self._check_open()
        return {t.name: t.count for t in self._topics}

    def _find(self, name):
        key = _fq(name)
        for t in self._topics:
            if _fq(t.name) == key:
                return t
        return None

    def _remap_text(self):
        return ', '.join(f'{k} -> {v}' for k, v in self._remap.items())

    def _available(self):
        items = []
        for t in sorted(self._topics, key=lambda t: _fq(t.name)):
            shown = t.name if t.name == t.bag_name else f'{t.name} (bag topic {t.bag_name})'
            items.append(f'{shown} [{t.msgtype}]')
        text = ', '.join(items) if items else 'no topics'
        if self._remap:
            text += f'; remap: {self._remap_text()}'
        return text

    def require(self, topics):
        """Check that every ``{topic: msgtype}`` is in the bag with that type.

        :raises BagTopicError: listing every missing or mistyped topic and the topics and
            types the bag has.
        """
        self._check_open()
        problems = []
        for name, msgtype in topics.items():
            t = self._find(name)
            if t is None:
                problems.append(f'missing topic {name} [{msgtype}]')
            elif t.msgtype != msgtype:
                problems.append(f'topic {name} has type {t.msgtype}, expected {msgtype}')
        if problems:
            raise BagTopicError(
                f'bag {self.path}: {"; ".join(problems)}. The bag has: {self._available()}')

    # -- messages ------------------------------------------------------------------------

    def messages(self, topics=None, raw=False):
        """Iterate ``(topic, stamp_ns, msg)`` in timestamp order.

        :param topics: iterable of topic names to read (default: all). Each message is
            yielded under the name given here (``odom`` and ``/odom`` both match ``/odom``).
        :param raw: yield the CDR bytes instead of deserialized rclpy messages.
        :raises BagTopicError: (immediately) a requested topic is not in the bag.
        :raises BagError: (while iterating) corrupt data or an unavailable message type.
        """
        self._check_open()
        if isinstance(topics, str):
            topics = [topics]
        if topics is None:
            selected = [(t, t.name) for t in self._topics]
        else:
            selected, missing = [], []
            for name in topics:
                t = self._find(name)
                if t is None:
                    missing.append(name)
                else:
                    selected.append((t, name))
            if missing:
                raise BagTopicError(f'bag {self.path}: missing topic(s) {", ".join(missing)}. '
                                    f'The bag has: {self._available()}')
        out_name = {t.bag_name: name for t, name in selected}
        conns = [c for t, _ in selected for c in t.connections]
        classes = {}
        if not raw:
            for c in conns:
                classes[c.msgtype] = message_class(c.msgtype)
        return self._iterate(conns, out_name, classes, raw)

    def _iterate(self, conns, out_name, classes, raw):
        if not conns:
            return
        from rclpy.serialization import deserialize_message

        it = self._reader.messages(connections=conns)
        while True:
            try:
                conn, stamp, data = next(it)
            except StopIteration:
                return
            except Exception as exc:
                ki = interrupt_in(exc)
                if ki is not None:
                    raise ki
                raise self._fail(f'truncated or corrupt ({_one_line(exc)})') from exc
            if raw:
                yield out_name[conn.topic], stamp, data
                continue
            try:
                msg = deserialize_message(data, classes[conn.msgtype])
            except Exception as exc:
                # Ctrl-C while the C++ deserializer ran the message's Python constructor
                # comes back as "TypeError: Unable to convert function return value", the
                # KeyboardInterrupt as its cause: an interrupt, not a corrupt bag
                ki = interrupt_in(exc)
                if ki is not None:
                    raise ki
                raise self._fail(
                    f'corrupt {conn.msgtype} message on {conn.topic} at {stamp} ns '
                    f'({_one_line(exc)})') from exc
            yield out_name[conn.topic], stamp, msg

"""``active-sfm-lines bag repair``: a readable bag from a recording that was cut short.

A recorder (``active-sfm-lines record``, ``demo --record``) writes into a hidden
``.<name>.<random>.partial`` directory and renames it to ``<name>`` when it closes the bag
(:class:`~.bagio.BagWriter`). Killed before that (SIGKILL, power loss, out of memory), it
leaves the partial directory: a ``<name>/<name>.mcap`` without its summary and footer (or a
``<name>.db3`` whose last transaction is not committed) and no ``metadata.yaml``. Like
``mcap recover`` / ``ros2 bag reindex``, :func:`repair` reads every complete record of such a
file, in file order:

* MCAP: schema and channel records, complete chunks (decompressed, CRC checked when set),
  messages outside chunks, and the complete messages of an incomplete uncompressed chunk at
  the end; it stops at the first incomplete or unreadable record (the tail the recorder was
  writing when it died) and reports what that tail held, as far as its header tells;
* sqlite3: the committed messages (a hot journal is rolled back first, on a copy).

and writes them into a new rosbag2 bag (MCAP, ``metadata.yaml``) next to the partial
directory, under the name the recording was to have. The crashed recording is left as it
was. Messages the recorder had received but not yet written when it died are not in the
file: the recorders flush at least every :data:`~.bagio.FLUSH_PERIOD` s, so that is at most
about that much (see :meth:`.bagio.BagWriter.flush`).
"""

from contextlib import nullcontext
import os
from pathlib import Path
import shutil
import sqlite3
import struct
import tempfile

from .bagio import _partial_root, BagError, BagExistsError, BagReader, BagWriter, FLUSH_PERIOD

__all__ = ['RepairError', 'find_recording', 'scan_mcap', 'repair', 'format_report']

MAGIC = b'\x89MCAP0\r\n'
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 1, 2, 3, 4, 5, 6
OP_DATA_END = 0x0F
_U16, _U32, _U64 = struct.Struct('<H'), struct.Struct('<I'), struct.Struct('<Q')


class RepairError(BagError):
    """Nothing to repair at that path, or nothing could be recovered."""


# --------------------------------------------------------------------------------------------
# Locating the recording
# --------------------------------------------------------------------------------------------

def find_recording(path):
    """Return ``(storage file, storage, default output path)`` for a crashed recording.

    ``path``: the ``.partial`` directory, the bag directory in it, or the storage file.
    """
    p = Path(os.path.abspath(os.fspath(path)))
    if not p.exists():
        crashed = sorted(p.parent.glob(f'.{p.name}.*.partial')) if p.parent.is_dir() else []
        raise RepairError(f'cannot repair {p}: no such file or directory' + (
            f'; the unfinished recording of it is {crashed[-1]}' if crashed else ''))
    if p.is_file():
        files = [p]
    else:
        files = sorted(f for pat in ('*.mcap', '*.db3', '*/*.mcap', '*/*.db3')
                       for f in p.glob(pat) if f.is_file())
    files = [f for f in files if f.suffix in ('.mcap', '.db3')]
    if not files:
        raise RepairError(f'cannot repair {p}: no .mcap or .db3 file in it')
    if len(files) > 1:
        raise RepairError(f'cannot repair {p}: several storage files ('
                          + ', '.join(str(f) for f in files) + '); name one')
    f = files[0]
    if (f.parent / 'metadata.yaml').is_file():
        try:
            BagReader(f.parent).close()
        except BagError:
            pass
        else:
            raise RepairError(f'cannot repair {p}: {f.parent} is a readable bag, nothing to '
                              'repair')
    root = _partial_root(f)
    if root is not None:
        out = root.parent / f.parent.name
    else:
        out = f.parent.parent / f'{f.parent.name}.repaired' if not p.is_file() else \
            f.parent / f'{f.stem}.repaired'
    return f, ('mcap' if f.suffix == '.mcap' else 'sqlite3'), out


# --------------------------------------------------------------------------------------------
# MCAP
# --------------------------------------------------------------------------------------------

def _string(buf, pos):
    (n,) = _U32.unpack_from(buf, pos)
    pos += 4
    if pos + n > len(buf):
        raise ValueError('string past the end of its record')
    return bytes(buf[pos:pos + n]).decode(), pos + n


class _Scan:
    """What a scan of an MCAP file found (filled by :func:`scan_mcap`)."""

    def __init__(self):
        self.schemas = {}         # id -> (name, encoding, data)
        self.channels = {}        # id -> (topic, schema id, encoding, metadata bytes)
        self.chunks = 0           # complete chunks read
        self.bad_chunks = []      # (offset, reason) of complete but unreadable chunks
        self.salvaged = 0         # messages read from the incomplete chunk at the end
        self.footer = False       # the file was complete
        self.data_end = False     # the data section was complete (summary may be cut)
        self.size = 0
        self.good_bytes = 0       # bytes up to the end of the last complete record
        self.tail = None          # description of the incomplete record at the end
        self.tail_span = None     # (start, end) log times the incomplete chunk declared


def _records(buf, start=0):
    """Yield ``(op, body, end)`` of the complete records in ``buf``; stop at a cut one."""
    pos = start
    n = len(buf)
    while pos + 9 <= n:
        op = buf[pos]
        (length,) = _U64.unpack_from(buf, pos + 1)
        if pos + 9 + length > n:
            return
        yield op, memoryview(buf)[pos + 9:pos + 9 + length], pos + 9 + length
        pos += 9 + length


def _handle(scan, op, body, emit):
    """Apply one record (not a chunk) of the data section."""
    if op == OP_SCHEMA:
        (sid,) = _U16.unpack_from(body, 0)
        name, pos = _string(body, 2)
        enc, pos = _string(body, pos)
        (n,) = _U32.unpack_from(body, pos)
        scan.schemas.setdefault(sid, (name, enc, bytes(body[pos + 4:pos + 4 + n]).decode()))
    elif op == OP_CHANNEL:
        cid, sid = struct.unpack_from('<HH', body, 0)
        topic, pos = _string(body, 4)
        enc, pos = _string(body, pos)
        (n,) = _U32.unpack_from(body, pos)
        scan.channels.setdefault(cid, (topic, sid, enc, bytes(body[pos + 4:pos + 4 + n])))
    elif op == OP_MESSAGE:
        if len(body) < 22:
            raise ValueError(f'message record of {len(body)} bytes')
        (cid,) = _U16.unpack_from(body, 0)
        (log_time,) = _U64.unpack_from(body, 6)
        emit(cid, log_time, bytes(body[22:]))


def _chunk_records(body, complete):
    """Return (start, end, compression, records bytes) of a chunk record's body.

    ``complete``: the whole record is there (CRC and sizes are checked); else the records
    of an uncompressed chunk are returned as far as they go.
    """
    from rosbags.rosbag2.storage_mcap import decompress
    start, end, usize = struct.unpack_from('<QQQ', body, 0)
    (crc,) = _U32.unpack_from(body, 24)
    compression, pos = _string(body, 28)
    (csize,) = _U64.unpack_from(body, pos)
    data = body[pos + 8:pos + 8 + csize]
    if complete:
        if len(data) != csize:
            raise ValueError('chunk data longer than its record')
        return start, end, compression, decompress(bytes(data), compression, usize, crc)
    if compression:
        return start, end, compression, b''
    return start, end, compression, bytes(data)


def scan_mcap(path, emit, scan=None):
    """Read every complete record of the MCAP file ``path``; ``emit(channel id, ns, data)``.

    ``path`` may be a binary file object. Returns the :class:`_Scan` (``scan``, filled, if
    given). Records are applied in file order, so a channel's record is in
    ``scan.channels`` when its messages are emitted.
    """
    scan = _Scan() if scan is None else scan
    with (nullcontext(path) if hasattr(path, 'read') else open(path, 'rb')) as f:
        size = f.seek(0, 2)
        f.seek(0)
        scan.size = size
        magic = f.read(8)
        if len(magic) < 8 and MAGIC.startswith(magic):
            raise RepairError(f'nothing to recover from {path}: the file has {size} bytes')
        if magic != MAGIC:
            raise RepairError(f'cannot repair {path}: not an MCAP file (bad magic)')
        pos = 8
        scan.good_bytes = 8
        while True:
            head = f.read(9)
            if not head:
                break
            if len(head) < 9:
                scan.tail = f'a record header cut after {len(head)} of 9 bytes'
                break
            op = head[0]
            (length,) = _U64.unpack_from(head, 1)
            cut = length > size - pos - 9
            body = f.read(min(length, max(size - pos - 9, 0)))
            if op == OP_FOOTER:
                scan.footer = not cut
                scan.good_bytes = size if not cut else pos
                break
            if cut:
                scan.tail = f'an incomplete {_OP_NAMES.get(op, f"0x{op:02x}")} record ' \
                    f'({len(body)} of {length} bytes)'
                if op == OP_CHUNK:
                    _salvage(scan, body, emit)
                break
            if op == OP_CHUNK:
                try:
                    _, _, _, records = _chunk_records(body, True)
                except Exception as exc:      # a complete but unreadable chunk: skip it
                    scan.bad_chunks.append((pos, ' '.join(str(exc).split())))
                else:
                    for rop, rbody, _ in _records(records):
                        _handle(scan, rop, rbody, emit)
                    scan.chunks += 1
            elif op == OP_DATA_END:
                scan.data_end = True
            elif not scan.data_end:
                _handle(scan, op, body, emit)
            pos += 9 + length
            scan.good_bytes = pos
    return scan


def _salvage(scan, body, emit):
    """Messages of the incomplete chunk at the end of the file (uncompressed chunks)."""
    if len(body) >= 16:
        start, end = struct.unpack_from('<QQ', body, 0)
        scan.tail_span = (start, end) if start <= end else None
    try:
        _, _, compression, records = _chunk_records(body, False)
    except (struct.error, ValueError, UnicodeDecodeError):
        return
    if compression:
        scan.tail += f', {compression}-compressed: not readable'
        return
    n = 0
    for op, rbody, _ in _records(records):
        try:
            _handle(scan, op, rbody, emit)
        except (struct.error, ValueError, UnicodeDecodeError):
            break
        n += op == OP_MESSAGE
    scan.salvaged = n


_OP_NAMES = {OP_HEADER: 'header', OP_SCHEMA: 'schema', OP_CHANNEL: 'channel',
             OP_MESSAGE: 'message', OP_CHUNK: 'chunk', 7: 'message index', 8: 'chunk index',
             0x0B: 'statistics', 0x0C: 'metadata', OP_DATA_END: 'data end'}


# --------------------------------------------------------------------------------------------
# Repair
# --------------------------------------------------------------------------------------------

class _Out:
    """The repaired bag being written: topics added as their messages come."""

    def __init__(self, writer):
        self.w = writer
        self.topics = {}          # key -> topic name in the output (or None: skipped)
        self.types = {}
        self.counts = {}
        self.skipped = {}         # topic -> (type, reason, messages)
        self.start = self.end = None

    def add(self, key, topic, msgtype, qos):
        try:
            name = self.w.add_topic(topic, msgtype, qos=qos or None)
        except ValueError as exc:
            self.topics[key] = None
            self.skipped[topic] = [msgtype, ' '.join(str(exc).split()), 0]
            return
        self.topics[key] = name
        self.types[name] = msgtype
        self.counts[name] = 0

    def write(self, key, ns, data):
        name = self.topics[key]
        if name is None:
            return
        self.w.write(name, ns, data)
        self.counts[name] += 1
        self.start = ns if self.start is None else min(self.start, ns)
        self.end = ns if self.end is None else max(self.end, ns)


def _repair_mcap(src, out):
    """Copy every complete message of the MCAP file ``src``; return the scan."""
    from rosbags.rosbag2.storage_mcap import get_qos
    scan = _Scan()

    def emit(cid, ns, data):
        if cid not in out.topics:
            ch = scan.channels.get(cid)
            if ch is None:
                out.topics[cid] = None
                out.skipped[f'<channel {cid}>'] = ['?', 'no channel record', 0]
            else:
                topic, sid, _, meta = ch
                schema = scan.schemas.get(sid)
                try:
                    qos = get_qos(meta)
                except Exception:
                    qos = []
                out.add(cid, topic, schema[0] if schema else '?', qos)
        if out.topics[cid] is None:
            ch = scan.channels.get(cid)
            out.skipped[ch[0] if ch else f'<channel {cid}>'][2] += 1
            return
        out.write(cid, ns, data)
    scan_mcap(src, emit, scan)
    for cid in sorted(set(scan.channels) - set(out.topics)):    # topics without messages
        emit_topic = scan.channels[cid]
        schema = scan.schemas.get(emit_topic[1])
        try:
            qos = get_qos(emit_topic[3])
        except Exception:
            qos = []
        out.add(cid, emit_topic[0], schema[0] if schema else '?', qos)
    return scan


def _repair_sqlite(src, out):
    """Copy the committed messages of a .db3 (on a copy: a hot journal is rolled back)."""
    from rosbags.rosbag2.metadata import parse_qos
    with tempfile.TemporaryDirectory(prefix='.active-sfm-lines-repair-') as tmp:
        copy = Path(tmp) / src.name
        shutil.copyfile(src, copy)
        for suffix in ('-journal', '-wal', '-shm'):
            j = src.with_name(src.name + suffix)
            if j.exists():
                shutil.copyfile(j, copy.with_name(copy.name + suffix))
        con = sqlite3.connect(copy)
        try:
            cols = {r[1] for r in con.execute('PRAGMA table_info(topics)')}
            if not {'id', 'name', 'type'} <= cols:
                raise RepairError(f'cannot repair {src}: no topics table')
            qcol = 'offered_qos_profiles' if 'offered_qos_profiles' in cols else "''"
            for tid, name, msgtype, qos in con.execute(
                    f'SELECT id, name, type, {qcol} FROM topics ORDER BY id'):
                try:
                    q = parse_qos(qos) if qos else []
                except Exception:
                    q = []
                out.add(tid, name, msgtype, q)
            for tid, ns, data in con.execute(
                    'SELECT topic_id, timestamp, data FROM messages ORDER BY timestamp, id'):
                if out.topics.get(tid) is None:
                    continue
                out.write(tid, ns, data)
        except sqlite3.DatabaseError as exc:
            raise RepairError(f'cannot repair {src}: {exc}') from None
        finally:
            con.close()


def repair(path, output=None, overwrite=False):
    """Recover the crashed recording at ``path`` into a new bag; return the report dict.

    ``output``: the repaired bag (default: the name the recording was to have, next to its
    ``.partial`` directory; ``<name>.repaired`` for a storage file elsewhere).
    :raises RepairError: nothing recoverable; :class:`BagExistsError`: output exists.
    """
    src, storage, default = find_recording(path)
    out_path = Path(os.path.abspath(os.fspath(output))) if output else default
    if out_path == src or src.is_relative_to(out_path):
        raise RepairError(f'cannot repair {src} into {out_path}: the output would contain '
                          'or replace the recording')
    if (out_path.exists() or out_path.is_symlink()) and not overwrite:
        raise BagExistsError(f'output {out_path} already exists (use --output to choose '
                             'another, or --overwrite)')
    scan = None
    with BagWriter(out_path, storage='mcap', overwrite=overwrite,
                   custom_data={'repaired_from': str(src)}) as w:
        out = _Out(w)
        if storage == 'mcap':
            scan = _repair_mcap(src, out)
        else:
            _repair_sqlite(src, out)
        total = sum(out.counts.values())
        if not total:
            raise RepairError(_nothing(src, scan))
    return _report(src, storage, out_path, out, scan)


def _nothing(src, scan):
    why = ''
    if scan is not None:
        why = (f': the file holds no complete message ({scan.size} bytes'
               + (f', ending in {scan.tail}' if scan.tail else '') + ')')
    return (f'nothing to recover from {src}{why}; a recorder killed within about '
            f'{FLUSH_PERIOD:g} s of its first message has written none')


def _report(src, storage, out_path, out, scan):
    total = sum(out.counts.values())
    rep = {'source': str(src), 'storage': storage, 'output': str(out_path),
           'messages': dict(out.counts), 'types': dict(out.types), 'total': total,
           'start_ns': out.start, 'end_ns': out.end,
           'duration_s': (out.end - out.start) * 1e-9 if total else 0.0,
           'skipped_topics': {k: {'type': v[0], 'reason': v[1], 'messages': v[2]}
                              for k, v in out.skipped.items()}}
    if scan is not None:
        rep.update({'complete_file': scan.footer, 'chunks': scan.chunks,
                    'unreadable_chunks': [{'offset': o, 'reason': r} for o, r in scan.bad_chunks],
                    'salvaged_from_incomplete_chunk': scan.salvaged,
                    'file_bytes': scan.size, 'lost_bytes': scan.size - scan.good_bytes
                    if not scan.footer else 0,
                    'lost_tail': scan.tail,
                    'lost_tail_span_ns': list(scan.tail_span) if scan.tail_span else None})
    return rep


def format_report(rep):
    """Return the report as printed by ``bag repair`` (several lines)."""
    lines = [f"recovered {rep['total']} messages on {len(rep['messages'])} topic(s), "
             f"{rep['duration_s']:.3f} s of recording, from {rep['source']}:"]
    for t, n in rep['messages'].items():
        lines.append(f"  {t} [{rep['types'][t]}]: {n}")
    lost = []
    if rep.get('complete_file'):
        lost.append('nothing: the file was complete (only its metadata.yaml was missing)')
    elif rep['storage'] == 'mcap':
        if rep.get('lost_tail'):
            tail = f"the last {rep['lost_bytes']} bytes of the file, {rep['lost_tail']}"
            span = rep.get('lost_tail_span_ns')
            if span and rep['start_ns'] is not None:
                tail += (f", holding messages from {(span[0] - rep['start_ns']) * 1e-9:.3f} "
                         f"to {(span[1] - rep['start_ns']) * 1e-9:.3f} s")
            if rep.get('salvaged_from_incomplete_chunk'):
                tail += f" ({rep['salvaged_from_incomplete_chunk']} of them were salvaged)"
            lost.append(tail)
        lost.append(f'the messages the recorder had received but not yet written (at most '
                    f'about {FLUSH_PERIOD:g} s after the last recovered one)')
    else:
        lost.append('the messages of the uncommitted transaction (at most about '
                    f'{FLUSH_PERIOD:g} s after the last recovered one)')
    for c in rep.get('unreadable_chunks', ()):
        lost.append(f"an unreadable chunk at byte {c['offset']} ({c['reason']})")
    for t, v in rep['skipped_topics'].items():
        lost.append(f"topic {t} [{v['type']}], {v['messages']} messages: {v['reason']}")
    lines.append('lost: ' + '; '.join(lost))
    lines.append(f"repaired bag: {rep['output']} (the crashed recording was left as it was; "
                 'delete it once the repaired bag is checked)')
    return '\n'.join(lines)

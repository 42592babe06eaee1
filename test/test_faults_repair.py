"""Fault injection, recordings: flushing, crashed writers and ``bag repair`` (no DDS).

A writer that dies before closing its bag (a process killing itself with SIGKILL, or a file
cut at every possible length) must leave everything it flushed recoverable: ``bag repair``
gives a bag that BagReader reads, holding exactly the messages written before the cut, in
order, and says what was lost.
"""

import json
import os
from pathlib import Path
import signal
import subprocess
import sys

import pytest
from std_msgs.msg import String

from active_sfm_lines import cli
from active_sfm_lines.bags import bagio, repair as rp
from active_sfm_lines.bags.bagio import BagError, BagReader, BagWriter


def _seq(bag):
    with BagReader(bag) as rd:
        return [int(m.data[1:]) for _, _, m in rd.messages(['chatter'])]


def _crashed_mcap(tmp_path, n=60, flush_every=10):
    """Return the MCAP bytes of ``n`` messages flushed every ``flush_every``, closed."""
    with BagWriter(tmp_path / 'full', flush_period=3600) as w:
        w.add_topic('chatter', 'std_msgs/msg/String')
        w.add_topic('silent', 'std_msgs/msg/String')
        for k in range(n):
            w.write('chatter', 10 ** 9 + k * 10 ** 7, String(data=f'm{k}'))
            if k % flush_every == flush_every - 1:
                w.flush()
    return (tmp_path / 'full' / 'full.mcap').read_bytes()


def test_flush_puts_the_messages_in_the_file(tmp_path):
    w = BagWriter(tmp_path / 'b', flush_period=3600)
    w.open()
    try:
        w.add_topic('chatter', 'std_msgs/msg/String')
        for k in range(5):
            w.write('chatter', k + 1, String(data=f'm{k}'))
        (f,) = tmp_path.glob('.b.*.partial/b/b.mcap')
        found = []
        rp.scan_mcap(f, lambda c, ns, d: found.append(ns))
        assert found == []                       # still in the pending chunk (memory)
        w.flush()
        rp.scan_mcap(f, lambda c, ns, d: found.append(ns))
        assert found == [1, 2, 3, 4, 5]
    finally:
        w.abort()
    assert list(tmp_path.iterdir()) == []


def test_writes_flush_once_the_period_is_over(tmp_path, monkeypatch):
    now = [100.0]
    monkeypatch.setattr(bagio.time, 'monotonic', lambda: now[0])
    with BagWriter(tmp_path / 'b', flush_period=0.5) as w:
        w.add_topic('chatter', 'std_msgs/msg/String')
        for k in range(16):                    # one message every 0.125 s
            w.write('chatter', k + 1, String(data='x'))
            now[0] += 0.125
        assert w.flushes == 3                  # messages 4, 9, 14 waited 0.5 s
        now[0] += 0.25
        w.flush_due()                          # message 15 has waited 0.375 s
        assert w.flushes == 3
        now[0] += 0.125
        w.flush_due()                          # 0.5 s, and no write: a timer flushes it
        assert w.flushes == 4
    assert _seq_counts(tmp_path / 'b') == 16


def _seq_counts(bag):
    with BagReader(bag) as rd:
        return rd.message_count


def test_repair_recovers_every_complete_message_at_every_cut(tmp_path):
    """Cut the file at every byte: the messages read are a prefix, growing with the cut.

    The scan runs at every cut, the repair at every 250th and on the whole file: its bag
    holds exactly that prefix.
    """
    from io import BytesIO
    from rclpy.serialization import deserialize_message
    data = _crashed_mcap(tmp_path)
    f = tmp_path / 'cut' / 'cut.mcap'
    f.parent.mkdir()
    prev = 0
    seen = set()
    for cut in range(len(data) + 1):
        got = []
        try:
            rp.scan_mcap(BytesIO(data[:cut]), lambda c, ns, d: got.append(
                int(deserialize_message(d, String).data[1:])))
        except rp.RepairError as exc:
            assert cut < 8 and 'nothing to recover' in str(exc)
            continue
        assert got == list(range(len(got))) and len(got) >= prev, (cut, got)
        prev = len(got)
        seen.add(prev)
        if cut % 250 and cut != len(data):
            continue
        f.write_bytes(data[:cut])
        out = tmp_path / 'out'
        try:
            rep = rp.repair(f, out, overwrite=True)
        except rp.RepairError as exc:
            assert prev == 0 and 'nothing to recover' in str(exc)
            continue
        assert _seq(out) == got and rep['total'] == len(got)
    assert prev == 60 and rep['complete_file'] and rep['lost_bytes'] == 0
    assert rep['messages'] == {'/chatter': 60, '/silent': 0}
    assert seen == set(range(61))   # an uncompressed chunk cut short: its messages one by one


def _kill_self(tmp_path, storage, n_flushed, n_more):
    """Run a writer that flushes ``n_flushed`` messages, writes more, SIGKILLs itself."""
    code = f'''
import os, signal
from std_msgs.msg import String
from active_sfm_lines.bags.bagio import BagWriter
w = BagWriter({str(tmp_path / 'run')!r}, storage={storage!r}, flush_period=3600)
w.open()
w.add_topic('chatter', 'std_msgs/msg/String')
for k in range({n_flushed}):
    w.write('chatter', 10 ** 9 + k * 10 ** 7, String(data=f'm{{k}}'))
w.flush()
for k in range({n_flushed}, {n_flushed + n_more}):
    w.write('chatter', 10 ** 9 + k * 10 ** 7, String(data=f'm{{k}}'))
os.kill(os.getpid(), signal.SIGKILL)
'''
    root = str(Path(__file__).resolve().parents[1])
    r = subprocess.run([sys.executable, '-c', code], cwd=root, timeout=120,
                       env=dict(os.environ, PYTHONPATH=root))
    assert r.returncode == -signal.SIGKILL
    (partial,) = tmp_path.glob('.run.*.partial')
    return partial


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_sigkilled_writer_repaired_through_the_cli(tmp_path, storage, capsys):
    partial = _kill_self(tmp_path, storage, 40, 15)
    # the crashed recording is refused by the reader, which names the repair
    with pytest.raises(BagError, match='bag repair'):
        BagReader(partial)
    with pytest.raises(BagError, match='bag repair'):
        BagReader(tmp_path / 'run')
    js = tmp_path / 'rep.json'
    assert cli.main(['bag', 'repair', str(partial), '--json', str(js)]) == 0
    out, err = capsys.readouterr()
    assert err == ''
    assert out.startswith('recovered 40 messages on 1 topic(s), 0.390 s of recording')
    assert '/chatter [std_msgs/msg/String]: 40' in out and 'lost:' in out
    assert _seq(tmp_path / 'run') == list(range(40))         # default output: its name
    rep = json.loads(js.read_text())
    assert rep['messages'] == {'/chatter': 40} and rep['output'] == str(tmp_path / 'run')
    assert partial.is_dir()                                   # left as it was
    # once repaired, the output exists: a second repair is refused in one line
    assert cli.main(['bag', 'repair', str(partial)]) == 2
    assert 'already exists' in capsys.readouterr().err
    # the repaired bag replays offline like any bag (no estimate: it has no lines)
    rc = cli.main(['replay', str(tmp_path / 'run'), '-o', str(tmp_path / 'o')])
    assert rc == 2 and 'missing topic odom' in capsys.readouterr().err


def test_nothing_to_recover(tmp_path, capsys):
    partial = _kill_self(tmp_path, 'mcap', 0, 5)
    listing = sorted(p.name for p in tmp_path.iterdir())
    assert cli.main(['bag', 'repair', str(partial)]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and 'nothing to recover' in err
    assert sorted(p.name for p in tmp_path.iterdir()) == listing


def test_repair_names_what_was_lost(tmp_path):
    data = _crashed_mcap(tmp_path, n=30, flush_every=10)
    f = tmp_path / 'c' / 'c.mcap'
    f.parent.mkdir()
    # cut inside the third chunk's compressed-size field: its messages cannot be read
    chunks = [i for i in range(len(data)) if data[i] == 6 and data[i + 9:i + 17] ==
              (10 ** 9 + 20 * 10 ** 7).to_bytes(8, 'little')]
    assert len(chunks) == 1
    f.write_bytes(data[:chunks[0] + 30])
    rep = rp.repair(f, tmp_path / 'out')
    assert rep['total'] == 20 and not rep['complete_file']
    assert rep['lost_bytes'] == 30 and 'incomplete chunk record' in rep['lost_tail']
    text = rp.format_report(rep)
    assert 'lost: the last 30 bytes of the file' in text
    assert 'holding messages from 0.200 to 0.290 s' in text

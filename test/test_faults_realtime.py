"""Fault injection on real processes: SIGKILL and SIGINT at several moments.

SIGKILL during ``record`` then ``bag repair``; SIGINT during ``replay``, ``demo``,
``record`` and ``play``. The commands run as a user runs them, through the
``active-sfm-lines`` console script (``pip install .`` first). Moments are found from
what the process visibly does (numpy loaded: inside main; the bag file open; a node's
"ready" line; a temporary output directory appearing), not from wall-clock guesses, and
results are judged by message counts and stamps, so a loaded machine makes the tests
slower, not flaky.

* SIGKILL: a 50 Hz publisher (sequence number in ``frame_id``, publish time in the stamp)
  is recorded; after the kill, ``bag repair`` must give a bag that BagReader reads, holding
  every message from the first one on, without a gap, up to at most 1.5 s (of publish
  stamps) before the last one published.
* SIGINT: exit status 130, exactly one line from the command (ROS log lines aside) saying
  what was or was not written, no traceback, nothing blaming the input, and nothing
  half-written left: no ``.partial`` directory, no temporary file; what the line says was
  written is there and readable.
"""

import json
import os
import re
import signal
import subprocess
import sys
import time

import pytest

rclpy = pytest.importorskip('rclpy')
from rclpy.qos import QoSProfile  # noqa: E402
from std_msgs.msg import Header  # noqa: E402

from active_sfm_lines import cli  # noqa: E402
from active_sfm_lines.bags.bagio import BagReader  # noqa: E402
from active_sfm_lines.bags.record import record_sim  # noqa: E402

SCRIPT = os.path.join(os.path.dirname(sys.executable), 'active-sfm-lines')
pytestmark = pytest.mark.skipif(not os.path.exists(SCRIPT),
                                reason='console script not installed (pip install .)')
#: a recording may lose at most this much (s of publish stamps) when killed
MAX_LOSS = 1.5
ROS_LOG = re.compile(r'^\[(DEBUG|INFO|WARN)\] \[')


class Proc:
    """A command-line process with its stdout and stderr in files."""

    def __init__(self, args, tmp_path, name):
        self.out_path, self.err_path = tmp_path / f'{name}.out', tmp_path / f'{name}.err'
        self._out, self._err = open(self.out_path, 'w'), open(self.err_path, 'w')
        self.p = subprocess.Popen([SCRIPT, *args], stdout=self._out, stderr=self._err,
                                  env=dict(os.environ), cwd=tmp_path)

    def err(self):
        return self.err_path.read_text()

    def in_main(self):
        """Tell whether numpy is loaded: then it is inside cli.main (cli.py imports none)."""
        try:
            with open(f'/proc/{self.p.pid}/maps') as f:
                return '_multiarray_umath' in f.read()
        except OSError:
            return False

    def has_open(self, path):
        try:
            fds = os.listdir(f'/proc/{self.p.pid}/fd')
        except OSError:
            return False
        for fd in fds:
            try:
                if os.readlink(f'/proc/{self.p.pid}/fd/{fd}') == str(path):
                    return True
            except OSError:
                pass
        return False

    def finish(self, timeout=120):
        try:
            rc = self.p.wait(timeout)
        finally:
            if self.p.poll() is None:
                self.p.kill()
                self.p.wait(10)
            self._out.close()
            self._err.close()
        return rc, self.out_path.read_text(), self.err()

    def kill(self, sig):
        assert self.p.poll() is None, f'the process ended before the signal: {self.err()}'
        self.p.send_signal(sig)


def _wait(cond, timeout=90.0, what='', proc=None):
    t0 = time.monotonic()
    while not cond():
        if proc is not None and proc.p.poll() is not None:
            raise AssertionError(f'the process ended (status {proc.p.returncode}) before '
                                 f'{what}: {proc.err()[-3000:]}')
        if time.monotonic() - t0 > timeout:
            raise AssertionError(f'timed out waiting for {what}')
        time.sleep(0.005)


def _own_lines(err):
    return [ln for ln in err.splitlines() if ln.strip() and not ROS_LOG.match(ln)]


def _leftovers(root):
    """Temporary files and directories anywhere under ``root``."""
    out = []
    for d, dirs, files in os.walk(root):
        out += [os.path.join(d, n) for n in dirs + files
                if n.endswith(('.partial', '.tmp', '.old'))]
    return out


# --------------------------------------------------------------------------------------------
# A publisher in this process (the recorded topic)
# --------------------------------------------------------------------------------------------

@pytest.fixture
def ticks():
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node('ticker', context=ctx)
    pub = node.create_publisher(Header, 'ticks', QoSProfile(depth=100))

    class Ticks:
        stamps = []     # publish time (ns) of message k

        def matched(self):
            return pub.get_subscription_count() > 0

        def publish_for(self, seconds, stop=None):
            """Publish at 50 Hz for ``seconds`` (or until ``stop()``)."""
            t0 = nxt = time.monotonic()
            while time.monotonic() - t0 < seconds and not (stop and stop()):
                ns = time.time_ns()
                h = Header(frame_id=str(len(self.stamps)))
                h.stamp.sec, h.stamp.nanosec = divmod(ns, 10 ** 9)
                pub.publish(h)
                self.stamps.append(ns)
                nxt += 0.02
                time.sleep(max(0.0, nxt - time.monotonic()))
    yield Ticks()
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)


def _seqs(bag):
    with BagReader(bag) as rd:
        assert rd.topics() == {'/ticks': 'std_msgs/msg/Header'}
        return [int(m.frame_id) for _, _, m in rd.messages(['ticks'])]


# --------------------------------------------------------------------------------------------
# SIGKILL during record, then bag repair
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize('seconds', [1.0, 2.5, 4.0])
def test_sigkill_during_record_then_repair(seconds, tmp_path, ticks, capsys):
    rec = Proc(['record', 'ticks:std_msgs/msg/Header', '-o', str(tmp_path / 'run')],
               tmp_path, 'record')
    try:
        _wait(ticks.matched, what='the recorder to subscribe', proc=rec)
        ticks.publish_for(seconds)
        rec.kill(signal.SIGKILL)
    finally:
        rc, _, err = rec.finish()
    assert rc == -signal.SIGKILL, err
    (partial,) = tmp_path.glob('.run.*.partial')
    # what replay says of it
    assert cli.main(['replay', str(partial), '-o', str(tmp_path / 'o')]) == 2
    assert 'bag repair' in capsys.readouterr().err
    r = subprocess.run([SCRIPT, 'bag', 'repair', str(partial), '--json',
                        str(tmp_path / 'rep.json')], capture_output=True, text=True,
                       timeout=120)
    published = len(ticks.stamps)
    if r.returncode == 2:        # nothing on disk yet: allowed only for a short recording
        assert 'nothing to recover' in r.stderr
        span = (ticks.stamps[-1] - ticks.stamps[0]) * 1e-9
        assert span <= MAX_LOSS, (span, r.stderr)
        return
    assert r.returncode == 0, r.stderr
    got = _seqs(tmp_path / 'run')
    assert got == list(range(len(got))), 'messages lost before the last recovered one'
    lost_s = (ticks.stamps[-1] - ticks.stamps[got[-1]]) * 1e-9
    print(f'killed after {seconds} s: published {published}, recovered {len(got)}, '
          f'lost the last {lost_s:.3f} s')
    assert lost_s <= MAX_LOSS, (published, len(got), lost_s)
    assert f'recovered {len(got)} messages on 1 topic(s)' in r.stdout
    assert f'/ticks [std_msgs/msg/Header]: {len(got)}' in r.stdout and 'lost:' in r.stdout


# --------------------------------------------------------------------------------------------
# SIGINT during record
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize('moment', ['imports', 'recording', 'twice', 'sigterm'])
def test_sigint_during_record(moment, tmp_path, ticks):
    bag = tmp_path / 'run'
    rec = Proc(['record', 'ticks:std_msgs/msg/Header', '-o', str(bag)], tmp_path, 'record')
    try:
        if moment == 'imports':
            _wait(rec.in_main, what='numpy to load', proc=rec)
            rec.kill(signal.SIGINT)
        else:
            _wait(ticks.matched, what='the recorder to subscribe', proc=rec)
            ticks.publish_for(1.0)
            rec.kill(signal.SIGTERM if moment == 'sigterm' else signal.SIGINT)
            if moment == 'twice':
                time.sleep(0.02)
                rec.kill(signal.SIGINT)
            ticks.publish_for(0.5)     # still publishing while it finishes the bag
    finally:
        rc, out, err = rec.finish()
    lines = _own_lines(err)
    assert 'Traceback' not in err and len(lines) == 1, err
    assert _leftovers(tmp_path) == []
    if moment == 'imports':
        assert rc == 130 and re.fullmatch(
            r'active-sfm-lines( record)?: interrupted; nothing written', lines[0]), lines
        assert not bag.exists()
        return
    assert rc == (143 if moment == 'sigterm' else 130), err
    m = re.fullmatch(r'active-sfm-lines record: interrupted; recorded (\d+) messages into '
                     r'\S+: /ticks (\d+) \(bag complete\)', lines[0])
    assert m, lines
    got = _seqs(bag)
    assert len(got) == int(m[1]) == int(m[2]) > 10
    assert got == list(range(len(got)))


# --------------------------------------------------------------------------------------------
# SIGINT during replay
# --------------------------------------------------------------------------------------------

@pytest.fixture(scope='module')
def long_bag(tmp_path_factory):
    bag = tmp_path_factory.mktemp('bags') / 'sim40'
    record_sim(bag, duration=40.0)
    return bag


@pytest.mark.parametrize('moment', ['imports', 'opened', 'reading+0.2', 'reading+0.6',
                                    'reading+1.2', 'outputs'])
def test_sigint_during_replay(moment, tmp_path, long_bag):
    out = tmp_path / 'o'
    (mcap,) = long_bag.glob('*.mcap')
    rp = Proc(['replay', str(long_bag), '-o', str(out), '--json', str(tmp_path / 's.json')],
              tmp_path, 'replay')
    try:
        if moment == 'imports':
            _wait(rp.in_main, what='numpy to load', proc=rp)
        elif moment == 'outputs':
            _wait(lambda: any(tmp_path.glob('.o.*.partial')), what='the outputs', proc=rp)
        else:
            _wait(lambda: rp.has_open(mcap), what='the bag to be opened', proc=rp)
            if moment != 'opened':
                time.sleep(float(moment.split('+')[1]))
        rp.kill(signal.SIGINT)
    finally:
        rc, stdout, err = rp.finish()
    lines = _own_lines(err)
    assert rc == 130, err
    m = re.fullmatch(r'active-sfm-lines( replay)?: interrupted; (no output written|nothing '
                     r'written|wrote (\S+), nothing else)', lines[0]) if len(lines) == 1 else None
    assert m, err
    assert 'Traceback' not in err and 'corrupt' not in err and stdout == ''
    # the output is there, complete, exactly when the line says so (Ctrl-C during its
    # rename is held until the rename is done)
    assert out.exists() == (m[3] == str(out))
    if out.exists():
        assert moment == 'outputs' and (out / 'summary.json').is_file()
    assert not (tmp_path / 's.json').exists()
    assert _leftovers(tmp_path) == []


# --------------------------------------------------------------------------------------------
# SIGINT during demo
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize('moment', ['imports', 'nodes starting', 'running', 'figures'])
def test_sigint_during_demo(moment, tmp_path):
    bag, figs, js = tmp_path / 'rec', tmp_path / 'd', tmp_path / 'd.json'
    # at the figures the bag is checked whole: on simulated time (same figures code) its
    # message count is exact, where the wall-clock run's depends on the machine's load
    clock = ['--deterministic'] if moment == 'figures' else []
    dm = Proc(['demo', '--duration', '3', '--lines', '1', '--output', str(figs), '--json',
               str(js), '--record', str(bag)] + clock, tmp_path, 'demo')
    try:
        if moment == 'imports':
            _wait(dm.in_main, what='numpy to load', proc=dm)
        elif moment == 'nodes starting':
            _wait(lambda: 'sim_base ready' in dm.err(), what='sim_base', proc=dm)
        elif moment == 'running':
            _wait(lambda: 'controller ready' in dm.err(), what='the controller', proc=dm)
            time.sleep(1.0)
        else:
            _wait(bag.exists, what='the bag to be closed', proc=dm)
        dm.kill(signal.SIGINT)
    finally:
        rc, stdout, err = dm.finish()
    lines = _own_lines(err)
    assert rc == 130, err
    assert 'Traceback' not in err and len(lines) == 1, err
    m = re.fullmatch(r'active-sfm-lines( demo)?: interrupted; (nothing written|wrote (.*), '
                     r'nothing else)', lines[0])
    assert m, lines
    written = m[3].split(', ') if m[3] else []
    assert not js.exists() and _leftovers(tmp_path) == []
    assert bag.exists() == (str(bag) in written)
    if moment == 'figures':
        assert written[0] == str(bag)
        with BagReader(bag) as rd:
            assert rd.message_counts()['/odom'] == 150        # 3 s at 50 Hz
    for f in written[1:]:
        assert f.startswith(str(figs)) and os.path.getsize(f) > 10000
    if figs.exists():
        assert sorted(str(p) for p in figs.iterdir()) == sorted(written[1:])


# --------------------------------------------------------------------------------------------
# SIGINT during play
# --------------------------------------------------------------------------------------------

def _wait_for_clock(proc):
    """Wait until ``proc`` has published a /clock message (the player has started)."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import qos_profile_sensor_data
    from rosgraph_msgs.msg import Clock
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        node = rclpy.create_node('play_probe', context=ctx)
        got = []
        node.create_subscription(Clock, '/clock', got.append, qos_profile_sensor_data)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        _wait(lambda: ex.spin_once(timeout_sec=0.05) or got, what='a /clock from the player',
              proc=proc)
        ex.shutdown()
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)


def test_sigint_during_play(tmp_path, long_bag):
    js = tmp_path / 'p.json'
    pl = Proc(['play', str(long_bag), '--json', str(js)], tmp_path, 'play')
    try:
        _wait(lambda: pl.has_open(next(long_bag.glob('*.mcap'))), what='the bag', proc=pl)
        _wait_for_clock(pl)                  # playing: on a loaded machine that takes a while
        time.sleep(0.5)
        pl.kill(signal.SIGINT)
    finally:
        rc, stdout, err = pl.finish()
    lines = _own_lines(err)
    assert rc == 130 and 'Traceback' not in err and stdout == '', err
    m = re.fullmatch(r'active-sfm-lines play: interrupted; published (\d+) messages in \S+ s: '
                     r'(.*); summary \S+', lines[0]) if len(lines) == 1 else None
    assert m, err
    s = json.loads(js.read_text())
    assert s['interrupted'] and sum(s['messages'].values()) == int(m[1]) > 0
    assert int(m[1]) < 4000          # stopped well before the 40 s bag's end

"""Fault injection, interrupts (in process, deterministic): Ctrl-C is never an input error.

A KeyboardInterrupt raised where Ctrl-C can land -- inside the C++ deserializer's call of a
message constructor, inside a figure or summary write, before a recording starts -- must end
the command with status 130 and one line saying what was or was not written, never with a
message blaming the bag, and leave no half-written file.
"""

import gc
import os
import signal
import sys
import threading

import pytest

rclpy = pytest.importorskip('rclpy')
from nav_msgs.msg import Odometry  # noqa: E402
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402

from active_sfm_lines import cli, figures, guards  # noqa: E402
from active_sfm_lines.bags.bagio import BagError, BagReader  # noqa: E402
from active_sfm_lines.bags.record import record, record_sim  # noqa: E402
from active_sfm_lines.core import metrics  # noqa: E402


def _ctrl_c(sig):
    """Send ``sig`` to the main thread: handled before this returns, as a test needs.

    ``os.kill(os.getpid(), sig)`` lets the kernel pick any thread of the process (DDS has
    several); on a loaded machine that thread may run the C handler only after the code
    under test has left the block the signal was meant for, and the test flakes.
    """
    signal.pthread_kill(threading.main_thread().ident, sig)


@pytest.fixture(scope='module')
def sim_bag(tmp_path_factory):
    bag = tmp_path_factory.mktemp('bags') / 'sim'
    record_sim(bag, duration=2.0)
    return bag


def _interrupting_init(monkeypatch, cls, at):
    """Make the ``at``-th construction of ``cls`` raise KeyboardInterrupt (a Ctrl-C there)."""
    orig = cls.__init__
    n = [0]

    def init(self, *a, **k):
        n[0] += 1
        if n[0] == at:
            raise KeyboardInterrupt
        orig(self, *a, **k)
    monkeypatch.setattr(cls, '__init__', init)
    return n


def test_ctrl_c_inside_deserialization_is_an_interrupt(sim_bag, tmp_path, monkeypatch,
                                                       capsys):
    # the mechanism: pybind11 reports it as a TypeError caused by the KeyboardInterrupt
    data = serialize_message(Odometry())
    n = _interrupting_init(monkeypatch, Odometry, 1)
    with pytest.raises(TypeError, match='Unable to convert function return value') as ei:
        deserialize_message(data, Odometry)
    assert isinstance(ei.value.__cause__, KeyboardInterrupt)
    assert guards.interrupt_in(ei.value) is ei.value.__cause__
    # the reader re-raises the interrupt instead of calling the bag corrupt
    n[0] = -20
    with BagReader(sim_bag) as rd, pytest.raises(KeyboardInterrupt):
        for _ in rd.messages(['odom']):
            pass
    assert n[0] == 1
    # and through the command line: 130, one line, no output
    n[0] = -50
    out = tmp_path / 'o'
    rc = cli.main(['replay', str(sim_bag), '-o', str(out)])
    _, err = capsys.readouterr()
    assert rc == 130 and err.splitlines() == [
        'active-sfm-lines replay: interrupted; no output written']
    assert not out.exists() and list(tmp_path.iterdir()) == []
    # a really corrupt message still is one
    monkeypatch.undo()
    with pytest.raises(BagError, match='corrupt nav_msgs/msg/Odometry'):
        _corrupt_read(tmp_path)


def _corrupt_read(tmp_path):
    from active_sfm_lines.bags.bagio import BagWriter
    with BagWriter(tmp_path / 'bad') as w:
        w.add_topic('odom', 'nav_msgs/msg/Odometry')
        w.write('odom', 1, b'\x00\x01\x00\x00\xff\xff')
    with BagReader(tmp_path / 'bad') as rd:
        list(rd.messages())


def test_deferred_signals_and_the_console_handler(monkeypatch):
    before = signal.getsignal(signal.SIGINT)
    with guards.DeferredSignals() as d:
        _ctrl_c(signal.SIGINT)
        _ctrl_c(signal.SIGTERM)
        assert d.signum == signal.SIGINT
        with pytest.raises(KeyboardInterrupt) as ei:
            d.check()
        assert guards.signal_of(ei.value) == signal.SIGINT
    assert signal.getsignal(signal.SIGINT) is before
    # console: a Ctrl-C raises; a second within the grace period does not; later ones do
    now = [1000.0]
    monkeypatch.setattr(guards.time, 'monotonic', lambda: now[0])
    monkeypatch.setattr(guards, '_RAISED', [])
    with pytest.raises(KeyboardInterrupt):
        guards.console_sigint(signal.SIGINT, None)
    now[0] += guards.GRACE - 0.1
    assert guards.console_sigint(signal.SIGINT, None) is None
    now[0] += 0.2
    with pytest.raises(KeyboardInterrupt):
        guards.console_sigint(signal.SIGINT, None)


def test_del_of_an_object_half_built_by_ctrl_c_is_not_printed(monkeypatch):
    """After a Ctrl-C only: an AttributeError in __del__ is dropped; all else reaches the hook.

    (Seen in the demo's 'nodes starting' case: rclpy's RcutilsLogger cut short in __init__.)
    """
    class Half:
        def __init__(self):
            raise KeyboardInterrupt            # before the attribute __del__ reads

        def __del__(self):
            self.pair

    class Broken:
        def __del__(self):
            raise RuntimeError('a real fault')

    def half():
        try:
            Half()
        except KeyboardInterrupt:
            pass
        gc.collect()

    seen = []
    monkeypatch.setattr(guards, '_RAISED', [])
    monkeypatch.setattr(sys, 'unraisablehook',
                        lambda u: guards.unraisable_after_interrupt(u, seen.append))
    half()
    assert [u.exc_type for u in seen] == [AttributeError]     # no Ctrl-C yet: printed
    guards._RAISED.append(0.0)
    half()
    assert len(seen) == 1                                      # after one: dropped
    Broken()
    gc.collect()
    assert [u.exc_type for u in seen] == [AttributeError, RuntimeError]


def _raise_at(monkeypatch, target):
    def boom(*a, **k):
        raise KeyboardInterrupt
    monkeypatch.setattr(target, boom)


def _files(root):
    return sorted(os.path.relpath(os.path.join(d, f), root)
                  for d, _, fs in os.walk(root) for f in fs)


def test_interrupted_simulate_says_what_it_wrote(tmp_path, monkeypatch, capsys):
    out, js = tmp_path / 'sim', tmp_path / 's.json'
    args = ['simulate', '--duration', '0.5', '--output', str(out), '--json', str(js),
            '--compare']
    _raise_at(monkeypatch, 'active_sfm_lines.cli._run')
    assert cli.main(args) == 130
    assert capsys.readouterr().err.splitlines() == [
        'active-sfm-lines simulate: interrupted; nothing written']
    assert _files(tmp_path) == []
    monkeypatch.undo()
    _raise_at(monkeypatch, 'active_sfm_lines.figures.velocity_comparison')
    assert cli.main(args) == 130
    assert capsys.readouterr().err.splitlines() == [
        f'active-sfm-lines simulate: interrupted; wrote {out / "fig3.png"}, nothing else']
    assert _files(tmp_path) == ['sim/fig3.png']
    monkeypatch.undo()
    # Ctrl-C inside savefig and inside the JSON write: no partial file is left
    _raise_at(monkeypatch, 'matplotlib.figure.Figure.savefig')
    assert cli.main(args) == 130
    assert _files(tmp_path) == ['sim/fig3.png']
    monkeypatch.undo()
    _raise_at(monkeypatch, 'os.replace')
    with pytest.raises(KeyboardInterrupt):
        metrics.write_json(str(js), {'a': 1})
    monkeypatch.undo()
    assert _files(tmp_path) == ['sim/fig3.png']
    assert cli.main(args) == 0 and sorted(_files(tmp_path)) == [
        's.json', 'sim/fig3.png', 'sim/law_variants.png']
    assert figures  # the module whose writes are atomic


def test_interrupted_montecarlo(tmp_path, monkeypatch, capsys):
    _raise_at(monkeypatch, 'active_sfm_lines.core.metrics.montecarlo_summary')
    assert cli.main(['montecarlo', '--runs', '3', '--duration', '0.2', '--json',
                     str(tmp_path / 'mc.json')]) == 130
    assert capsys.readouterr().err.splitlines() == [
        'active-sfm-lines montecarlo: interrupted; nothing written']
    assert _files(tmp_path) == []


def test_interrupted_montecarlo_compare(tmp_path, monkeypatch, capsys):
    """Ctrl-C in the second variant's summary, then in the JSON write: nothing written."""
    args = ['montecarlo', '--compare', '--variants', 'passive,information', '--runs', '2',
            '--duration', '0.2', '--json', str(tmp_path / 'cmp.json')]
    calls = []
    real = metrics.compare_summary

    def second(res):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(res)
    monkeypatch.setattr('active_sfm_lines.core.metrics.compare_summary', second)
    assert cli.main(args) == 130
    assert capsys.readouterr().err.splitlines() == [
        'active-sfm-lines montecarlo: interrupted; nothing written']
    assert _files(tmp_path) == [] and len(calls) == 2
    monkeypatch.undo()
    _raise_at(monkeypatch, 'os.replace')
    assert cli.main(args) == 130
    assert capsys.readouterr().err.splitlines() == [
        'active-sfm-lines montecarlo: interrupted; nothing written']
    assert _files(tmp_path) == []
    monkeypatch.undo()
    assert cli.main(args) == 0 and _files(tmp_path) == ['cmp.json']


def test_record_interrupted_before_it_started_keeps_nothing(tmp_path):
    def ready(node):
        _ctrl_c(signal.SIGINT)
    with pytest.raises(KeyboardInterrupt):
        record(tmp_path / 'bag', {'chatter': 'std_msgs/msg/String'}, on_ready=ready)
    assert list(tmp_path.iterdir()) == []


def test_interrupted_repair_leaves_only_the_crashed_recording(tmp_path, monkeypatch, capsys):
    from active_sfm_lines.bags import repair as rp
    from active_sfm_lines.bags.bagio import BagWriter
    from std_msgs.msg import String
    w = BagWriter(tmp_path / 'run', flush_period=3600)
    w.open()
    for k in range(30):
        w.write('chatter', k + 1, String(data=f'm{k}'))
    w.flush()
    w._writer.storage.bio.close()
    listing = _files(tmp_path)
    assert cli.main(['bag', 'repair', str(tmp_path / 'run')]) == 2
    assert 'the unfinished recording of it is ' in capsys.readouterr().err
    (partial,) = tmp_path.glob('.run.*.partial')
    orig = rp._Out.write

    def write(self, *a):
        if sum(self.counts.values()) == 20:
            raise KeyboardInterrupt
        orig(self, *a)
    monkeypatch.setattr(rp._Out, 'write', write)
    assert cli.main(['bag', 'repair', str(partial), '--json', str(tmp_path / 'r.json')]) == 130
    assert capsys.readouterr().err.splitlines() == [
        'active-sfm-lines bag repair: interrupted; nothing written']
    assert _files(tmp_path) == listing


def test_ctrl_c_while_a_bag_is_closed_finishes_it_first(tmp_path, monkeypatch):
    from active_sfm_lines.bags.bagio import BagWriter
    from std_msgs.msg import String
    orig = BagWriter._install

    def install(self, built):
        _ctrl_c(signal.SIGINT)        # Ctrl-C in the middle of the close
        orig(self, built)
    monkeypatch.setattr(BagWriter, '_install', install)
    with pytest.raises(KeyboardInterrupt):
        with BagWriter(tmp_path / 'b') as w:
            w.write('chatter', 1, String(data='x'))
    assert _files(tmp_path) == ['b/b.mcap', 'b/metadata.yaml']     # complete, no .partial
    with BagReader(tmp_path / 'b') as rd:
        assert rd.message_count == 1


def test_ctrl_c_while_the_replay_output_is_renamed(sim_bag, tmp_path, monkeypatch, capsys):
    from active_sfm_lines.bags import outputs
    orig = os.rename

    def rename(src, dst):
        if str(dst) == str(tmp_path / 'o'):
            _ctrl_c(signal.SIGINT)
        orig(src, dst)
    monkeypatch.setattr(outputs.os, 'rename', rename)
    assert cli.main(['replay', str(sim_bag), '-o', str(tmp_path / 'o'), '--no-figures']) == 130
    assert capsys.readouterr().err.splitlines() == [
        f'active-sfm-lines replay: interrupted; wrote {tmp_path / "o"}, nothing else']
    assert sorted(os.listdir(tmp_path)) == ['o'] and (tmp_path / 'o' / 'summary.json').is_file()

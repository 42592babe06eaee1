"""Fault injection, arguments: every command refuses bad input in one line before any work.

Each bad argument, unwritable output path (a regular file in the path, /proc, an existing
file where a directory goes, a directory where a file goes) and size whose memory would
explode must give exit status 2 and exactly one line on stderr, with the work functions
(the simulation, the demo loop, the replay, the recorder, the player, the repair) never
called and nothing left on disk. The valid variant of each command does reach its work
function, so the checks are not refusing everything.
"""

import os

import pytest

from active_sfm_lines import cli, guards
from active_sfm_lines.bags.bagio import BagWriter

WORK = {
    'simulate': 'active_sfm_lines.cli._run',
    'montecarlo': 'active_sfm_lines.cli._run',
    'demo': 'active_sfm_lines.demo.run_demo',
    'replay': 'active_sfm_lines.bags.replay.replay',
    'record': 'active_sfm_lines.bags.record.record',
    'play': 'active_sfm_lines.bags.play.play',
    'bag': 'active_sfm_lines.bags.repair.repair',
}


class WorkStarted(Exception):
    pass


@pytest.fixture
def no_work(monkeypatch):
    """Replace every work function by one that records the call and raises WorkStarted."""
    calls = []
    for target in set(WORK.values()):
        def fake(*a, _target=target, **k):
            calls.append(_target)
            raise WorkStarted(_target)
        monkeypatch.setattr(target, fake)
    return calls


@pytest.fixture
def place(tmp_path):
    """Make a directory with a bag, a crashed recording, a regular file, plain directories."""
    from std_msgs.msg import String
    bag = tmp_path / 'bag'
    with BagWriter(bag) as w:
        w.write('chatter', 1, String(data='x'))
    w = BagWriter(tmp_path / 'crashed', flush_period=1.0)     # a recorder killed: no close
    w.open()
    w.write('chatter', 1, String(data='x'))
    w.flush()
    w._writer.storage.bio.close()
    (partial,) = tmp_path.glob('.crashed.*.partial')
    (tmp_path / 'file').write_text('a regular file')
    (tmp_path / 'dir').mkdir()
    (tmp_path / 'nonbag').mkdir()
    (tmp_path / 'nonbag' / 'mine.txt').write_text('not a bag')
    return {'T': str(tmp_path), 'BAG': str(bag), 'PARTIAL': str(partial),
            'FILE': str(tmp_path / 'file'), 'DIR': str(tmp_path / 'dir'),
            'NONBAG': str(tmp_path / 'nonbag')}


def _listing(root):
    return sorted(os.path.relpath(os.path.join(d, f), root)
                  for d, dirs, files in os.walk(root) for f in files + dirs)


def _run(argv, place, capsys):
    argv = [a.format(**place) for a in argv]
    before = _listing(place['T'])
    rc = cli.main(argv)
    out, err = capsys.readouterr()
    assert _listing(place['T']) == before, 'a refused command left files behind'
    return rc, out, err


# (argv, text expected in the error line); {T} tmp dir, {FILE} a regular file, {DIR} a
# directory, {BAG} a bag, {PARTIAL} a crashed recording
UNWRITABLE = [
    '{FILE}/sub',                    # a regular file in the path
    '/proc/active-sfm-lines/out',    # a file system that takes no new files
]
BAD = [
    # simulate / montecarlo: numbers out of range, non-finite, wrong type
    (['simulate', '--noise-h', 'inf'], '--noise-h'),
    (['simulate', '--noise-h', 'nan'], '--noise-h'),
    (['simulate', '--noise-h', '-0.1'], '--noise-h'),
    (['simulate', '--noise-h', '2'], '--noise-h'),
    (['simulate', '--nu0', '1e300'], '--nu0'),
    (['simulate', '--nu0', '0'], '--nu0'),
    (['simulate', '--noise-twist', '-0.1'], '--noise-twist'),
    (['simulate', '--noise-twist', 'inf'], '--noise-twist'),
    (['simulate', '--duration', '0'], '--duration'),
    (['simulate', '--duration', '-1'], '--duration'),
    (['simulate', '--duration', 'inf'], '--duration'),
    (['simulate', '--duration', 'nan'], '--duration'),
    (['simulate', '--duration', 'ten'], '--duration'),
    (['simulate', '--dt', '0'], '--dt'),
    (['simulate', '--duration', '1', '--dt', '2'], '--dt'),
    (['simulate', '--alpha', '0'], '--alpha'),
    (['simulate', '--alpha', '1e300'], '--alpha'),
    (['simulate', '--k1', '-1'], '--k1'),
    (['simulate', '--k2', 'inf'], '--k2'),
    (['simulate', '--sigma-des', '0.2', '0.1'], '--sigma-des'),
    (['simulate', '--sigma-des', '0', '0.1'], '--sigma-des'),
    (['simulate', '--nu-max', '1e300'], '--nu-max'),
    (['simulate', '--seed', '-1'], '--seed'),
    (['simulate', '--lines', '5'], '--lines'),
    (['simulate', '--variant', 'fast'], '--variant'),
    (['simulate', '--alpha-final', '-1'], '--alpha-final'),
    (['simulate', '--alpha-final', 'nan'], '--alpha-final'),
    (['simulate', '--alpha-info', '0'], '--alpha-info'),
    (['simulate', '--alpha-info', 'inf'], '--alpha-info'),
    (['simulate', '--estimator', 'kalman'], '--estimator'),
    (['simulate', '--bogus'], '--bogus'),
    (['simulate', '--dt', '1e-9'], 'would need'),
    (['simulate', '--output', '{FILE}'], '--output'),
    (['simulate', '--json', '{DIR}'], '--json'),
    (['montecarlo', '--runs', '99999999999'], 'would need'),
    (['montecarlo', '--runs', '0'], '--runs'),
    (['montecarlo', '--runs', '-5'], '--runs'),
    (['montecarlo', '--noise-h', 'inf'], '--noise-h'),
    (['montecarlo', '--json', '{DIR}'], '--json'),
    (['montecarlo', '--compare', '--variants', 'passive,fast'], "'fast'"),
    (['montecarlo', '--compare', '--variants', 'passive,passive'], 'twice'),
    (['montecarlo', '--compare', '--variants', ''], "''"),
    (['montecarlo', '--variants', 'passive'], '--compare'),
    (['montecarlo', '--compare', '--runs', '0'], '--runs'),
    (['montecarlo', '--compare', '--runs', '99999999999'], 'would need'),
    (['montecarlo', '--compare', '--alpha-final', '-1'], '--alpha-final'),
    (['montecarlo', '--compare', '--json', '{DIR}'], '--json'),
    # demo
    (['demo', '--seed', '-1'], '--seed'),
    (['demo', '--seed', '99999999999'], '--seed'),
    (['demo', '--seed', str(2 ** 31)], '--seed'),
    (['demo', '--duration', '0'], '--duration'),
    (['demo', '--duration', 'nan'], '--duration'),
    (['demo', '--duration', 'inf'], '--duration'),
    (['demo', '--duration', '1e9'], 'would need'),
    (['demo', '--lines', '4'], '--lines'),
    (['demo', '--variant', 'fast'], '--variant'),
    (['demo', '--output', '{FILE}'], '--output'),
    (['demo', '--json', '{DIR}'], '--json'),
    (['demo', '--record', '{BAG}'], 'already exists'),
    (['demo', '--record', '{NONBAG}', '--overwrite'], 'not a bag'),
    (['demo', '--record', '{FILE}', '--overwrite'], 'not a directory'),
    # replay
    (['replay', '{T}/missing', '-o', '{T}/o'], 'no such file'),
    (['replay', '{PARTIAL}', '-o', '{T}/o'], 'bag repair'),
    (['replay', '{T}/crashed', '-o', '{T}/o'], 'bag repair'),
    (['replay', '{BAG}', '-o', '{DIR}'], '--overwrite'),
    (['replay', '{BAG}', '-o', '{FILE}', '--overwrite'], 'not a directory'),
    (['replay', '{BAG}', '-o', '{T}/o', '--json', '{DIR}'], '--json'),
    (['replay', '{BAG}', '-o', '{T}/o', '--tracker-lines', '0'], '--tracker-lines'),
    (['replay', '{BAG}', '-o', '{T}/o', '--tracker-lines', '99999999'], '--tracker-lines'),
    (['replay', '{BAG}', '-o', '{T}/o', '--remap', 'odom'], 'remap'),
    # play
    (['play', '{BAG}', '--rate', '0'], '--rate'),
    (['play', '{BAG}', '--rate', '-1'], '--rate'),
    (['play', '{BAG}', '--rate', 'inf'], '--rate'),
    (['play', '{BAG}', '--rate', 'nan'], '--rate'),
    (['play', '{BAG}', '--clock-rate', 'inf'], '--clock-rate'),
    (['play', '{BAG}', '--clock-rate', '0'], '--clock-rate'),
    (['play', '{BAG}', '--clock-rate', '1e9'], '--clock-rate'),
    (['play', '{BAG}', '--delay', '-1'], '--delay'),
    (['play', '{BAG}', '--delay', 'nan'], '--delay'),
    (['play', '{BAG}', '--topics', 'a', '--exclude', 'b'], 'exclusive'),
    (['play', '{BAG}', '--remap', 'x'], 'remap'),
    (['play', '{T}/missing'], 'no such file'),
    (['play', '{PARTIAL}'], 'bag repair'),
    (['play', '{BAG}', '--json', '{DIR}'], '--json'),
    # record
    (['record', '-o', '{BAG}'], 'already exists'),
    (['record', '-o', '{NONBAG}', '--overwrite'], 'not a bag'),
    (['record', '-o', '{T}/r', '--duration', '0'], '--duration'),
    (['record', '-o', '{T}/r', '--duration', 'nan'], '--duration'),
    (['record', '-o', '{T}/r', '--duration', 'inf'], '--duration'),
    (['record', '-o', '{T}/r', 'odom:not a type'], 'not a type'),
    (['record', '-o', '{T}/r', 'odom:foo_msgs/msg/Bar'], 'foo_msgs/msg/Bar'),
    (['record', '-o', '{T}/r', ':nav_msgs/msg/Odometry'], 'bad topic'),
    (['record', '-o', '{T}/r', '--json', '{DIR}'], '--json'),
    (['record'], '--output'),
    # bag repair
    (['bag'], 'required'),
    (['bag', 'repair', '{T}/missing'], 'no such file'),
    (['bag', 'repair', '{DIR}'], 'no .mcap or .db3'),
    (['bag', 'repair', '{BAG}'], 'nothing to repair'),
    (['bag', 'repair', '{PARTIAL}', '-o', '{BAG}'], 'already exists'),
    (['bag', 'repair', '{PARTIAL}', '--json', '{DIR}'], '--json'),
] + [
    (cmd + [opt, path], opt)
    for path in UNWRITABLE
    for cmd, opt in ((['simulate'], '--output'), (['simulate'], '--json'),
                     (['montecarlo'], '--json'), (['montecarlo', '--compare'], '--json'),
                     (['demo'], '--output'), (['demo'], '--json'),
                     (['demo'], '--record'),
                     (['replay', '{BAG}', '--no-figures'], '--output'),
                     (['replay', '{BAG}', '-o', '{T}/o'], '--json'),
                     (['play', '{BAG}'], '--json'),
                     (['record'], '--output'),
                     (['record', '-o', '{T}/r'], '--json'),
                     (['bag', 'repair', '{PARTIAL}'], '--output'),
                     (['bag', 'repair', '{PARTIAL}'], '--json'))
]


@pytest.mark.parametrize('argv, text', BAD, ids=[' '.join(a) for a, _ in BAD])
def test_bad_argument_one_line_exit_2_before_work(argv, text, place, no_work, capsys):
    rc, out, err = _run(argv, place, capsys)
    assert rc == 2, (rc, out, err)
    assert no_work == [], 'the work started before the argument was refused'
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith('active-sfm-lines'), err
    assert text in lines[0], lines[0]
    assert 'Traceback' not in err and not out


@pytest.mark.skipif(os.geteuid() == 0, reason='root writes into a read-only directory')
def test_read_only_directory(tmp_path, no_work, capsys):
    ro = tmp_path / 'ro'
    ro.mkdir()
    ro.chmod(0o500)
    try:
        assert cli.main(['simulate', '--output', str(ro / 'out')]) == 2
        assert 'Permission denied' in capsys.readouterr().err
    finally:
        ro.chmod(0o700)
    assert no_work == []


GOOD = [
    ['simulate', '--output', '{T}/sim', '--json', '{T}/new/s.json', '--noise-h', '1',
     '--noise-twist', '1', '--nu0', '10', '--seed', str(2 ** 63 - 1)],
    ['montecarlo', '--runs', '1000', '--json', '{T}/mc.json'],
    ['montecarlo', '--compare', '--variants', 'information,passive', '--runs', '100',
     '--alpha-final', '0.5', '--alpha-info', '1', '--json', '{T}/cmp.json'],
    ['simulate', '--variant', 'information', '--compare', '--output', '{T}/si'],
    ['demo', '--variant', 'passive', '--output', '{T}/dv'],
    ['demo', '--seed', str(2 ** 31 - 1), '--output', '{T}/d', '--record', '{T}/rec',
     '--json', '{T}/d.json'],
    ['demo', '--record', '{BAG}', '--overwrite'],
    ['replay', '{BAG}', '-o', '{T}/o', '--json', '{T}/o.json', '--tracker-lines', '50'],
    ['play', '{BAG}', '--rate', '1000', '--clock-rate', '1000', '--json', '{T}/p.json'],
    ['record', '-o', '{T}/r', 'odom:nav_msgs/msg/Odometry', '--duration', '1'],
    ['record', '-o', '{BAG}', '--overwrite'],
    ['bag', 'repair', '{PARTIAL}', '--json', '{T}/rep.json'],
]


@pytest.mark.parametrize('argv', GOOD, ids=[' '.join(a) for a in GOOD])
def test_valid_arguments_reach_the_work(argv, place, no_work, capsys):
    with pytest.raises(WorkStarted):
        _run(argv, place, capsys)
    assert no_work == [WORK[argv[0]]]


def test_memory_estimate_bounds_the_measured_peak():
    """cli.sim_memory is at least the traced peak of a simulation, and within 3x of it."""
    import tracemalloc
    from active_sfm_lines.core.simulation import paper_scenario, planar_scenario, SimConfig
    for runner, base, runs, lines in ((paper_scenario, '6dof', 300, 1),
                                      (paper_scenario, '6dof', 100, 3),
                                      (planar_scenario, 'planar', 200, 3)):
        cfg = SimConfig(duration=1.0, base=base)
        steps = int(round(cfg.duration / cfg.dt)) + 1
        tracemalloc.start()
        try:
            runner(cfg, runs=runs, n_lines=lines, seed=0)
            peak = tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()
        est = cli.sim_memory(steps, runs, lines)
        assert peak <= est <= 3 * peak, (base, runs, lines, peak, est)


def test_memory_refusal_names_the_estimate(capsys):
    assert cli.main(['montecarlo', '--runs', '99999999999']) == 2
    err = capsys.readouterr().err
    assert 'would need 105.3 PiB' in err and 'available' in err
    with pytest.raises(guards.UsageError, match=r'would need 2\.0 TiB'):
        guards.check_memory(2 * 2 ** 40, 'x', available=2 ** 30)
    assert guards.format_bytes(2.1 * 2 ** 40) == '2.1 TiB'


def test_demo_seed_range_is_the_nodes():
    """Check demo --seed against the range sim_base declares for its seed."""
    rclpy = pytest.importorskip('rclpy')
    from active_sfm_lines.ros.nodes.sim_base import SimBaseNode
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        node = SimBaseNode(context=ctx)
        try:
            (r,) = node.describe_parameter('seed').integer_range
            assert (r.from_value, r.to_value) == cli.DEMO_SEED_RANGE
        finally:
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)

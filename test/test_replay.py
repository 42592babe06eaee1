"""Offline replay (``active-sfm-lines replay``): outputs, equivalence with the core, bad input.

The bags are simulated runs written straight to disk (record.record_sim, no DDS).
"""

import csv
import json
import os
from pathlib import Path
import shutil

import numpy as np
import pytest
from rosbags.rosbag2 import Reader
import yaml

from active_sfm_lines import cli, figures
from active_sfm_lines.ros import msgs
from active_sfm_lines.bags import outputs, replay as rp
from active_sfm_lines.bags.bagio import BagReader, BagWriter
from active_sfm_lines.bags.record import record_sim


@pytest.fixture(scope='module')
def sim_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp('bags') / 'sim'
    counts = record_sim(path, duration=4.0, n_lines=3, seed=3)
    assert counts == {'odom': 201, 'lines/normals': 121, 'ground_truth/lines': 121}
    return path


def run_cli(args, capsys):
    rc = cli.main(args)
    out, err = capsys.readouterr()
    return rc, out, err


def direct(bag, params=None):
    """Feed the bag to the Estimator by hand, as the node would: {stamp: result}."""
    core = rp.make_estimator(params or rp.estimator_params())
    out = {}
    with BagReader(bag) as rd:
        for topic, _, m in rd.messages(['odom', 'lines/normals']):
            if topic == 'odom':
                core.add_odom(msgs.stamp_to_sec(m.header.stamp), *msgs.odom_twist(m))
            else:
                t = msgs.stamp_to_sec(m.header.stamp)
                out[t] = core.add_normals(t, *msgs.cloud_to_normals(m))
    return out


def read_estimates(bag, images=False):
    """Estimates of an output bag; from images it also holds the tracker's two topics."""
    want = {'/lines/estimates': 'sensor_msgs/msg/PointCloud2'}
    if images:
        want.update({'/lines/normals': 'sensor_msgs/msg/PointCloud2',
                     '/lines/segments': 'sensor_msgs/msg/PointCloud2'})
    with BagReader(bag) as rd:
        assert rd.topics() == want
        return {msgs.stamp_to_sec(m.header.stamp): (m.header.frame_id,) + tuple(
            msgs.cloud_to_estimates(m)) for _, _, m in rd.messages(['lines/estimates'])}


def test_replay_outputs_and_equivalence_with_the_core(sim_bag, tmp_path, capsys):
    out = tmp_path / 'out'
    rc, stdout, _ = run_cli(['replay', str(sim_bag), '-o', str(out), '--json',
                             str(tmp_path / 's.json'), '--no-progress'], capsys)
    assert rc == 0
    assert 'final error' in stdout and '| line |' in stdout
    s = json.loads((tmp_path / 's.json').read_text())
    assert s == json.loads((out / 'summary.json').read_text())
    assert [ln['id'] for ln in s['lines']] == [0, 1, 2]
    assert s['input'] == 'normals' and s['estimates'] == 121 and s['ground_truth']
    for ln in s['lines']:
        assert np.isfinite(ln['error']) and set(ln) >= {'id', 'error', 'convergence_time'}
    assert s['lines'][0]['error'] < 0.05 and s['lines'][2]['error'] < 0.05
    for name in ('states.png', 'errors.png', 'eigenvalues.png', 'velocities.png',
                 'summary.md', 'line_0.csv', 'line_1.csv', 'line_2.csv'):
        assert (out / name).is_file(), name
    assert not [p for p in tmp_path.iterdir() if p.name.startswith('.')]

    # the estimates bag: the node's layout, header of the normals, same numbers as the core
    est = read_estimates(out / 'estimates')
    ref = direct(sim_bag)
    assert sorted(est) == sorted(ref)
    for t, (frame, ids, d, h, l) in est.items():
        r = ref[t]
        assert frame == 'camera_optical_frame'
        assert np.array_equal(ids, r['ids'])
        assert np.abs(d - r['d']).max() < 1e-12 and np.abs(h - r['h']).max() < 1e-12
        assert np.abs(l - r['l']).max() < 1e-12

    # CSV: one row per estimate, errors against the truth
    with open(out / 'line_2.csv') as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 121
    assert float(rows[-1]['error']) == pytest.approx(s['lines'][2]['error'])
    assert float(rows[-1]['l']) == pytest.approx(s['lines'][2]['depth'])

    # deterministic: a second replay writes the same estimates
    out2 = tmp_path / 'out2'
    assert run_cli(['replay', str(sim_bag), '-o', str(out2), '--no-figures'], capsys)[0] == 0
    assert read_estimates(out2 / 'estimates').keys() == est.keys()
    for t, v in read_estimates(out2 / 'estimates').items():
        assert all(np.array_equal(a, b) for a, b in zip(v[1:], est[t][1:]))
    assert not (out2 / 'states.png').exists()


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_bags_read_back_with_rosbags_reader(sim_bag, tmp_path, storage, capsys):
    src = tmp_path / f'sim_{storage}'
    record_sim(src, duration=1.0, storage=storage)
    out = tmp_path / 'out'
    assert run_cli(['replay', str(src), '-o', str(out), '--no-figures', '--storage',
                    storage], capsys)[0] == 0
    for bag, topics in ((src, {'/odom', '/lines/normals', '/ground_truth/lines'}),
                        (out / 'estimates', {'/lines/estimates'})):
        with Reader(bag) as r:
            assert {c.topic for c in r.connections} == topics
            meta = yaml.safe_load((Path(bag) / 'metadata.yaml').read_text())
            assert meta['rosbag2_bagfile_information']['storage_identifier'] == storage
            n = sum(1 for _ in r.messages())
            assert n == r.message_count > 0


def test_params_file_is_used(sim_bag, tmp_path, capsys):
    yml = tmp_path / 'est.yaml'
    yml.write_text('/**:\n  ros__parameters:\n    initial_depth: 3.0\n'
                   'estimator:\n  ros__parameters:\n    alpha: 50.0\n    alpha_final: 0.0\n')
    p = rp.estimator_params(str(yml))
    assert p['alpha'] == 50.0 and p['initial_depth'] == 3.0 and p['alpha_final'] == 0.0
    assert p['max_substep'] == 0.034          # node default: the file does not set it
    assert rp.estimator_params()['alpha'] == 300000.0       # node default = config/estimator.yaml
    out = tmp_path / 'o'
    assert run_cli(['replay', str(sim_bag), '-o', str(out), '--no-figures', '--params-file',
                    str(yml)], capsys)[0] == 0
    est = read_estimates(out / 'estimates')
    ref = direct(sim_bag, p)
    t = max(est)
    assert np.abs(est[t][4] - ref[t]['l']).max() < 1e-12
    assert np.abs(est[t][4] - direct(sim_bag)[t]['l']).max() > 1e-6
    yml.write_text('estimator:\n  ros__parameters:\n    alpha: -1.0\n')
    rc, _, err = run_cli(['replay', str(sim_bag), '-o', str(tmp_path / 'x'),
                          '--params-file', str(yml)], capsys)
    assert rc == 2 and 'alpha' in err and 'range' in err and 'Traceback' not in err
    assert not (tmp_path / 'x').exists()


def _raw(bag):
    """Return the messages of a bag as (topic, log time, serialized bytes): bit for bit."""
    with Reader(bag) as r:
        return [(c.topic, t, bytes(raw)) for c, t, raw in r.messages()]


def test_no_file_config_file_and_one_key_files_give_identical_outputs(
        sim_bag, tmp_path, capsys):
    """Params files layer on the node's defaults: a one-key file changes that key only."""
    from active_sfm_lines.ros.paths import config_file
    half = tmp_path / 'half.yaml'
    half.write_text('estimator:\n  ros__parameters:\n    marker_half_length: 2.0\n')
    frame = tmp_path / 'frame.yaml'     # the bag's frame, written out
    frame.write_text('/**:\n  ros__parameters:\n    camera_frame: camera_optical_frame\n')
    runs = {'bare': [], 'config': ['--params-file', config_file('estimator')],
            'half': ['--params-file', str(half)], 'frame': ['--params-file', str(frame)],
            'int': ['-p', 'alpha:=300000'],           # an integer for a double
            'layered': ['--params-file', config_file('estimator'), '--params-file', str(half),
                        '-p', 'marker_half_length:=1.0']}
    got = {}
    for k, extra in runs.items():
        out = tmp_path / k
        rc, _, err = run_cli(['replay', str(sim_bag), '-o', str(out), '--no-figures',
                              '--no-progress'] + extra, capsys)
        assert rc == 0, err
        s = json.loads((out / 'summary.json').read_text())
        csvs = {f: (out / f).read_bytes() for f in s['files'] if f.endswith('.csv')}
        got[k] = (_raw(out / 'estimates'), csvs, s['parameters'])
    raw, csvs, params = got['bare']
    assert len(raw) == 121 and len(csvs) == 3
    assert params == rp.estimator_params()
    for k, (r, c, p) in got.items():
        assert r == raw and c == csvs, k                       # bit for bit
        diff = {n for n in p if p[n] != params[n]}
        assert diff == ({'marker_half_length'} if k == 'half' else set()), (k, diff)
    assert got['half'][2]['marker_half_length'] == 2.0


def test_one_key_file_for_the_robot_frame(sim_bag, tmp_path, capsys):
    """A bag whose camera frame is named differently needs that one key, nothing else."""
    bag = tmp_path / 'cam'
    record_sim(bag, duration=4.0, n_lines=3, seed=3, camera_frame='cam')
    rc, _, err = run_cli(['replay', str(bag), '-o', str(tmp_path / 'x'), '--no-figures'],
                         capsys)
    assert rc == 2 and "is not 'camera_optical_frame'" in err      # every normals dropped
    yml = tmp_path / 'robot.yaml'
    yml.write_text('estimator:\n  ros__parameters:\n    camera_frame: cam\n')
    out, ref = tmp_path / 'robot', tmp_path / 'ref'
    assert run_cli(['replay', str(bag), '-o', str(out), '--no-figures', '--params-file',
                    str(yml)], capsys)[0] == 0
    assert run_cli(['replay', str(sim_bag), '-o', str(ref), '--no-figures'], capsys)[0] == 0
    est, want = read_estimates(out / 'estimates'), read_estimates(ref / 'estimates')
    assert est.keys() == want.keys()
    for t, (fr, *v) in est.items():
        assert fr == 'cam' and all(np.array_equal(a, b) for a, b in zip(v, want[t][1:]))
    p = json.loads((out / 'summary.json').read_text())['parameters']
    assert p == dict(rp.estimator_params(), camera_frame='cam')


def test_unknown_parameter_names_exit_2_with_the_closest_name(sim_bag, tmp_path, capsys):
    yml = tmp_path / 'mine.yaml'
    yml.write_text('estimator:\n  ros__parameters:\n    alpah: 500\n')
    for extra, name, near in ((['--params-file', str(yml)], 'alpah', 'alpha'),
                              (['-p', 'max_subtsep:=0.01'], 'max_subtsep', 'max_substep'),
                              (['-p', 'line_tracker:n_line:=2'], 'n_line', 'n_lines'),
                              (['-p', 'estimater:alpha:=1.0'], 'estimater', 'estimator')):
        rc, out, err = run_cli(['replay', str(sim_bag), '-o', str(tmp_path / 'x')] + extra,
                               capsys)
        assert rc == 2 and not out, extra
        assert len(err.strip().splitlines()) == 1 and 'Traceback' not in err, err
        assert f"'{name}'" in err and f"did you mean '{near}'" in err, err
    assert not (tmp_path / 'x').exists()
    # a shared /** section may hold another node's parameters
    yml.write_text('/**:\n  ros__parameters:\n    control_rate: 20.0\n    use_sim_time: true\n')
    assert run_cli(['replay', str(sim_bag), '-o', str(tmp_path / 'y'), '--no-figures',
                    '--params-file', str(yml)], capsys)[0] == 0


def test_missing_topic_lists_the_bag_topics(sim_bag, tmp_path, capsys):
    rc, _, err = run_cli(['replay', str(sim_bag), '-o', str(tmp_path / 'o'),
                          '--odom-topic', 'robot/odom'], capsys)
    assert rc == 2
    assert 'missing topic robot/odom [nav_msgs/msg/Odometry]' in err
    for t in ('/odom [nav_msgs/msg/Odometry]', '/lines/normals [sensor_msgs/msg/PointCloud2]',
              '/ground_truth/lines [sensor_msgs/msg/PointCloud2]'):
        assert t in err
    assert 'Traceback' not in err and not (tmp_path / 'o').exists()
    # a bag without normals nor images
    only = tmp_path / 'only_odom'
    with BagReader(sim_bag) as rd, BagWriter(only) as w:
        w.add_topic('odom', 'nav_msgs/msg/Odometry')
        for _, ns, data in rd.messages(['odom'], raw=True):
            w.write('odom', ns, data)
    rc, _, err = run_cli(['replay', str(only), '-o', str(tmp_path / 'o')], capsys)
    assert rc == 2 and 'missing topic lines/normals' in err and '/odom [nav_msgs' in err


def test_remap(sim_bag, tmp_path, capsys):
    moved = tmp_path / 'robot'
    with BagReader(sim_bag) as rd, BagWriter(moved) as w:
        for topic, msgtype in rd.topics().items():
            w.add_topic('/robot' + topic, msgtype)
        for topic, ns, data in rd.messages(raw=True):
            w.write('/robot' + topic, ns, data)
    args = ['replay', str(moved), '--no-figures', '--remap', '/robot/odom:=odom',
            '--remap', '/robot/ground_truth/lines:=ground_truth/lines',
            '--normals-topic', '/robot/lines/normals']
    assert run_cli(args + ['-o', str(tmp_path / 'o')], capsys)[0] == 0
    s = json.loads((tmp_path / 'o' / 'summary.json').read_text())
    assert s['estimates'] == 121 and s['ground_truth']
    rc, _, err = run_cli(['replay', str(moved), '-o', str(tmp_path / 'p'), '--remap', 'odom'],
                         capsys)
    assert rc == 2 and 'FROM:=TO' in err


def _truncate(path, keep):
    data = path.read_bytes()
    path.write_bytes(data[:int(len(data) * keep)])


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_corrupt_and_truncated_bags(tmp_path, storage, capsys):
    bag = tmp_path / 'bag'
    record_sim(bag, duration=1.0, storage=storage)
    (f,) = [p for p in bag.iterdir() if p.suffix in ('.mcap', '.db3')]
    _truncate(f, 0.5)
    rc, out, err = run_cli(['replay', str(bag), '-o', str(tmp_path / 'o')], capsys)
    assert rc == 2 and 'truncated or corrupt' in err and 'Traceback' not in out + err
    assert not (tmp_path / 'o').exists()
    f.write_bytes(b'\0garbage' * 100)
    rc, _, err = run_cli(['replay', str(bag), '-o', str(tmp_path / 'o')], capsys)
    assert rc == 2 and 'cannot read bag' in err and 'Traceback' not in err
    rc, _, err = run_cli(['replay', str(tmp_path), '-o', str(tmp_path / 'o')], capsys)
    assert rc == 2 and 'not a rosbag2 bag' in err


def test_existing_output_needs_overwrite(sim_bag, tmp_path, capsys):
    out = tmp_path / 'o'
    out.mkdir()
    (out / 'keep.txt').write_text('mine')
    rc, _, err = run_cli(['replay', str(sim_bag), '-o', str(out)], capsys)
    assert rc == 2 and 'already exists' in err and '--overwrite' in err
    rc, _, err = run_cli(['replay', str(sim_bag), '-o', str(out), '--overwrite'], capsys)
    assert rc == 2 and 'not a replay output' in err
    assert (out / 'keep.txt').read_text() == 'mine'
    shutil.rmtree(out)
    assert run_cli(['replay', str(sim_bag), '-o', str(out), '--no-figures'], capsys)[0] == 0
    first = (out / 'summary.json').stat().st_mtime_ns
    assert run_cli(['replay', str(sim_bag), '-o', str(out), '--no-figures'], capsys)[0] == 2
    assert run_cli(['replay', str(sim_bag), '-o', str(out), '--overwrite'], capsys)[0] == 0
    assert (out / 'states.png').exists() and (out / 'summary.json').stat().st_mtime_ns >= first
    assert sorted(p.name for p in tmp_path.iterdir()) == ['o']


def test_interrupted_replay_leaves_nothing(sim_bag, tmp_path, capsys, monkeypatch):
    out = tmp_path / 'o'

    def stop(n):
        if n == 200:
            raise KeyboardInterrupt
    with pytest.raises(KeyboardInterrupt):
        rp.replay(sim_bag, out, on_message=stop)
    assert list(tmp_path.iterdir()) == []
    # interrupted while writing the outputs (after the estimates bag), through the CLI

    def boom(*a, **k):
        raise KeyboardInterrupt
    monkeypatch.setattr(outputs, '_write_csv', boom)
    rc, _, err = run_cli(['replay', str(sim_bag), '-o', str(out)], capsys)
    assert rc == 130 and 'interrupted' in err
    assert list(tmp_path.iterdir()) == []
    # an existing output replaced with --overwrite survives an interrupted replacement
    monkeypatch.undo()
    assert run_cli(['replay', str(sim_bag), '-o', str(out), '--no-figures'], capsys)[0] == 0
    before = (out / 'summary.json').read_text()
    monkeypatch.setattr(figures, 'replay_figures', boom)
    assert run_cli(['replay', str(sim_bag), '-o', str(out), '--overwrite'], capsys)[0] == 130
    assert (out / 'summary.json').read_text() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ['o']


def test_dropped_input_is_reported(tmp_path, capsys):
    bag = tmp_path / 'bag'
    record_sim(bag, duration=1.0, camera_frame='other_frame')
    rc, _, err = run_cli(['replay', str(bag), '-o', str(tmp_path / 'o')], capsys)
    assert rc == 2 and 'no estimate was produced' in err and "'other_frame'" in err
    yml = tmp_path / 'p.yaml'
    yml.write_text("estimator:\n  ros__parameters:\n    camera_frame: ''\n")
    rc, out, err = run_cli(['replay', str(bag), '-o', str(tmp_path / 'o'), '--params-file',
                            str(yml), '--no-figures', '--json', str(tmp_path / 's.json')],
                           capsys)
    assert rc == 0
    assert json.loads((tmp_path / 's.json').read_text())['dropped'] == {'odometry': 0,
                                                                        'normals': 0}


def test_progress_bar(sim_bag, tmp_path, capsys):
    rc, _, err = run_cli(['replay', str(sim_bag), '-o', str(tmp_path / 'o'), '--progress',
                          '--no-figures'], capsys)
    assert rc == 0 and '100.0%' in err and '443/443 msgs' in err


def test_image_bag_runs_the_tracker_first(tmp_path, capsys):
    bag = tmp_path / 'img'
    counts = record_sim(bag, duration=1.5, images=True)
    assert counts['camera/image_raw'] == 46 and 'lines/normals' not in counts
    out = tmp_path / 'o'
    rc, stdout, _ = run_cli(['replay', str(bag), '-o', str(out), '--no-figures', '--json',
                             str(tmp_path / 's.json'), '--overlays', str(tmp_path / 'ov')],
                            capsys)
    assert rc == 0, stdout
    s = json.loads((tmp_path / 's.json').read_text())
    assert s['input'] == 'images' and s['tracker']['frames'] == 46
    assert len(list((tmp_path / 'ov').glob('overlay.*.png'))) == 46
    # the tracker's lines/normals and lines/segments go into the output bag, same headers
    with BagReader(out / 'estimates') as rd:
        got = {}
        for topic, _, m in rd.messages(['lines/normals', 'lines/segments']):
            got.setdefault(topic.lstrip('/'), []).append(m)
    assert len(got['lines/normals']) == len(got['lines/segments']) == 46
    for n, g in zip(got['lines/normals'], got['lines/segments']):
        assert n.header.stamp == g.header.stamp and n.header.frame_id == g.header.frame_id
        ids, ends = msgs.cloud_to_segments(g)
        assert np.array_equal(ids, msgs.cloud_to_normals(n)[0]) and ends.shape == (3, 2, 2)
    assert s['tracker']['init_frame'] == 0 and len(s['lines']) == 3
    assert sorted(ln['truth_id'] for ln in s['lines']) == [0, 1, 2]
    assert all(np.isfinite(ln['error']) for ln in s['lines'])
    est = read_estimates(out / 'estimates', images=True)
    assert len(est) == 46
    # the image stamps carry through the tracker to the estimates
    with BagReader(bag) as rd:
        stamps = {msgs.stamp_to_sec(m.header.stamp)
                  for _, _, m in rd.messages(['camera/image_raw'])}
    assert set(est) == stamps
    # images before any camera_info are counted as dropped, not fatal
    assert s['dropped']['images'] == 0


def test_estimator_params_match_the_node_declarations():
    """The replay's defaults and ranges are the estimator node's (no YAML file)."""
    pytest.importorskip('rclpy')
    from active_sfm_lines.ros.nodes import estimator as node_mod
    p = rp.estimator_params('')
    from active_sfm_lines import params as schema
    for k, (lo, hi) in node_mod.RANGES.items():
        assert schema.ranges(schema.ESTIMATOR)[k] == (lo, hi), k
    with pytest.raises(ValueError, match='alpha = 0 outside its range'):
        rp.estimator_params('', {'alpha': 0.0})
    assert p['alpha'] == 300000.0 and p['camera_frame'] == 'camera_optical_frame'
    assert Path(rp.default_params_file()).name == 'estimator.yaml'
    assert os.path.exists(rp.default_params_file())


def test_method_filter_and_batch(sim_bag, tmp_path, capsys):
    """--method filter publishes the filter's estimates; --method batch the fit of all data."""
    s = {}
    for m in ('filter', 'batch'):
        out = tmp_path / m
        rc, stdout, _ = run_cli(['replay', str(sim_bag), '-o', str(out), '--method', m,
                                 '--no-figures', '--json', str(tmp_path / f'{m}.json')], capsys)
        assert rc == 0 and 'final error' in stdout
        s[m] = json.loads((tmp_path / f'{m}.json').read_text())
        assert s[m]['method'] == m and [ln['id'] for ln in s[m]['lines']] == [0, 1, 2]
        assert read_estimates(out / 'estimates'), m
    ref = direct(sim_bag, rp.estimator_params('', {'method': 'filter'}))
    for t, (_, ids, d, h, l) in read_estimates(tmp_path / 'filter' / 'estimates').items():
        assert np.array_equal(ids, ref[t]['ids']) and np.abs(d - ref[t]['d']).max() < 1e-12
    assert s['batch']['batch']['loss'] == 'l2'
    for a, b in zip(s['filter']['lines'], s['batch']['lines']):
        assert a['error'] < 0.01 and b['error'] < 0.01, (a, b)
    with open(tmp_path / 'batch' / 'line_0.csv') as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 121 and rows[0]['gain'] == 'nan'
    # a robust loss is accepted
    rc, _, _ = run_cli(['replay', str(sim_bag), '-o', str(tmp_path / 'hub'), '--method',
                        'batch', '--loss', 'huber', '--no-figures'], capsys)
    assert rc == 0


def test_compare_tables_and_figure(sim_bag, tmp_path, capsys):
    out = tmp_path / 'cmp'
    rc, stdout, _ = run_cli(['replay', str(sim_bag), '-o', str(out), '--compare',
                             '--json', str(tmp_path / 'c.json')], capsys)
    assert rc == 0
    assert stdout.count('| method | final error | convergence time (s) |') == 3
    for m in ('observer', 'filter', 'batch'):
        assert f'| {m} |' in stdout
    assert (out / 'compare.png').is_file() and (out / 'compare.md').is_file()
    c = json.loads((tmp_path / 'c.json').read_text())['compare']
    assert c['ground_truth'] and [ln['id'] for ln in c['lines']] == [0, 1, 2]
    for ln in c['lines']:
        assert set(ln['methods']) == {'observer', 'filter', 'batch'}
        assert ln['methods']['batch']['convergence_time'] is None      # uses all data
        for m, e in ln['methods'].items():
            assert np.isfinite(e['error']), (m, e)
    # the compare's observer is the published one (default method)
    s = json.loads((out / 'summary.json').read_text())
    for a, ln in zip(s['lines'], c['lines']):
        assert a['error'] == ln['methods']['observer']['error']

    # without ground truth: the disagreement of the methods
    out = tmp_path / 'nogt'
    rc, stdout, _ = run_cli(['replay', str(sim_bag), '-o', str(out), '--compare',
                             '--truth-topic', 'nothing', '--json', str(tmp_path / 'n.json')],
                            capsys)
    assert rc == 0 and '| vs observer | vs filter | vs batch |' in stdout
    c = json.loads((tmp_path / 'n.json').read_text())['compare']
    assert not c['ground_truth']
    for ln in c['lines']:
        f = ln['methods']['filter']['disagreement']
        assert set(f) == {'observer', 'batch'} and f['batch'] < 0.01
        assert f['observer'] == ln['methods']['observer']['disagreement']['filter']
    assert (out / 'compare.png').is_file()

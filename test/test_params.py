"""The parameter schema (ROS-free): generated files, core defaults, layering, unknown names."""

import argparse
import inspect
import os
import re

import numpy as np
import pytest
import yaml

from active_sfm_lines import params as schema
from active_sfm_lines.core.estimator import Estimator
from active_sfm_lines.core.extrinsic import Extrinsic
from active_sfm_lines.core.law import ActiveLaw
from active_sfm_lines.core.observer import LineObserver
from active_sfm_lines.core.simulation import SimConfig
from active_sfm_lines.core.supervisor import Controller
from active_sfm_lines.params import generate
from active_sfm_lines.sim.world import SimCamera, SimWorld
from active_sfm_lines.vision.tracker import TrackerParams

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIG = os.path.join(ROOT, 'config')


def test_committed_config_and_docs_are_the_generated_ones():
    """config/*.yaml and the tables of docs/nodes.md: python -m active_sfm_lines.params."""
    assert generate.write_config(CONFIG, check=True) == [], \
        'run: python -m active_sfm_lines.params --write-config config/'
    assert generate.write_docs(os.path.join(ROOT, 'docs', 'nodes.md'), check=True) == [], \
        'run: python -m active_sfm_lines.params --write-docs docs/nodes.md'
    assert sorted(f for f in os.listdir(CONFIG) if f.endswith('.yaml')) == sorted(
        n + '.yaml' for n in schema.NODES)


@pytest.mark.parametrize('node', list(schema.NODES))
def test_config_file_holds_every_default_with_its_type(node):
    """Both ways: every key of the file is in the schema with that value and type, and back.

    Read with PyYAML (what the replay reads) and through the schema's own loader (which reads
    1e-3 as rcl does).
    """
    path = os.path.join(CONFIG, node + '.yaml')
    with open(path) as f:
        doc = yaml.safe_load(f)
    assert list(doc) == [node]
    values = doc[node]['ros__parameters']
    want = schema.defaults(node)
    assert list(values) == list(want)           # same names, same order
    for k, v in values.items():
        d = want[k]
        if d == [] and v == []:
            continue
        assert type(v) is type(d) and v == d, (k, v, d)
        if isinstance(d, list):
            assert all(type(x) is float for x in v), k
    assert schema.resolve(node, [path]) == schema.resolve(node) == want


@pytest.mark.parametrize('node', list(schema.NODES))
def test_defaults_pass_their_own_checks(node):
    for p in schema.schema_of(node):
        assert p.description, p.name
        assert schema.check_value(p, p.default, node) == p.default, p.name
        if p.kind in ('integer', 'double'):
            assert p.lo is not None and p.lo <= p.default <= p.hi, p.name
        if p.choices:
            assert p.default in p.choices


def test_the_cores_have_the_schema_defaults():
    """The schema reads its core defaults from the cores: one value, checked on the objects."""
    d = schema.defaults('estimator')
    e = Estimator()
    assert (d['alpha'], d['alpha_final'], d['alpha_info'], d['max_substep']) == (
        3e5, 5.0, 0.3, 0.034)
    assert (d['gain_schedule'], d['alpha_kappa']) == ('information', 10.0)
    assert e.alpha == d['alpha'] and e.alpha_final == d['alpha_final']
    assert e.alpha_info == d['alpha_info'] and e.obs.max_substep == d['max_substep']
    assert e.gain_schedule == d['gain_schedule'] and e.alpha_kappa == d['alpha_kappa']
    for k in ('initial_depth', 'id_timeout', 'max_gap', 'odom_hold'):
        assert getattr(e, k) == d[k], k
    assert e.twists.smoothing == d['odom_smoothing']
    d = schema.defaults('controller')
    c = Controller()
    assert d['sigma_des'] == [0.3, 0.6] and list(c.law.sigma_des) == d['sigma_des']
    assert (c.law.k1, c.law.k2, c.law.variant) == (d['k1'], d['k2'], d['variant'])
    for k in ('speed_max', 'accel_max', 'wz_max', 'wz_accel_max', 'start_speed',
              'input_timeout', 'max_duration', 'stop_on_convergence'):
        assert getattr(c, k) == d[k], k
    d = schema.defaults('sim_base')
    w = SimWorld()
    assert len(w.ids) == d['n_lines']
    for k in ('lag', 'start_delay', 'odom_noise', 'normal_noise'):
        assert getattr(w, k) == d[k], k
    assert inspect.signature(SimWorld).parameters['seed'].default == d['seed']
    cam = SimCamera()
    fx, fy, cx, cy = d['camera_k']
    assert np.array_equal(cam.K, [[fx, 0, cx], [0, fy, cy], [0, 0, 1]])
    assert np.array_equal(cam.D, d['camera_d'])
    assert cam.size == (d['image_width'], d['image_height'])
    assert (cam.noise_sigma, cam.blur_px) == (d['image_noise'], d['image_blur'])
    t = TrackerParams()
    for p in schema.TRACKER_TUNING:
        assert getattr(t, p.name) == p.default, p.name
    ext, ref = Extrinsic.from_rpy(d['camera_xyz'], d['camera_rpy']), Extrinsic()
    assert np.allclose(ext.R, ref.R, rtol=0, atol=1e-15) and np.array_equal(ext.t, ref.t)
    for node in schema.NODES:                  # one extrinsic, shared
        if 'camera_xyz' in schema.defaults(node):
            assert schema.get(node, 'camera_rpy') is schema.EXTRINSIC[1]


def test_the_paper_setup_is_one_set_of_values():
    """simulate/montecarlo take the paper's gains from SimConfig, as do the observer and law."""
    from active_sfm_lines import cli
    paper = SimConfig()
    assert (paper.alpha, paper.max_substep, tuple(paper.sigma_des)) == (
        2000.0, 0.005, (0.1, 0.2))
    sig = inspect.signature(LineObserver).parameters
    assert (sig['alpha'].default, sig['max_substep'].default) == (paper.alpha,
                                                                  paper.max_substep)
    sig = inspect.signature(ActiveLaw).parameters
    assert tuple(sig['sigma_des'].default) == tuple(paper.sigma_des)
    assert (sig['k1'].default, sig['k2'].default) == (paper.k1, paper.k2)
    p = argparse.ArgumentParser()
    cli._sim_args(p)
    a = p.parse_args([])
    assert (a.alpha, a.dt, tuple(a.sigma_des), a.k1, a.k2, a.nu_max, a.nu0, a.duration) == (
        paper.alpha, paper.dt, tuple(paper.sigma_des), paper.k1, paper.k2, paper.nu_max,
        paper.nu0, paper.duration)


def test_readme_statements_about_the_node_defaults():
    text = open(os.path.join(ROOT, 'README.md')).read()
    est, ctl = schema.defaults('estimator'), schema.defaults('controller')
    m = re.search(r"alpha decays from (\S+) to (\S+) as", text)
    assert m and (float(m[1]), float(m[2])) == (est['alpha'], est['alpha_final'])
    m = re.search(r'targets sigma\^2 = \[(\S+), (\S+)\] at up to (\S+) m/s', text)
    assert m and [float(m[1]), float(m[2])] == ctl['sigma_des']
    assert float(m[3]) == ctl['speed_max']
    m = re.search(r'camera optical frame (\S+) m above\s+base_link', text)
    assert m and float(m[1]) == est['camera_xyz'][2]
    m = re.search(r'alpha = (\S+), sigma_des\^2 = \[(\S+), (\S+)\]', text)    # the paper's
    assert m and (float(m[1].rstrip(',')), float(m[2]), float(m[3])) == (
        SimConfig.alpha, *SimConfig.sigma_des)


def _write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return str(p)


def test_files_and_overrides_layer_in_order(tmp_path):
    a = _write(tmp_path, 'a.yaml', '/**:\n  ros__parameters:\n    initial_depth: 3.0\n'
               '    control_rate: 20.0\n'           # the controller's, in a shared section
               'estimator:\n  ros__parameters:\n    alpha: 50\n    max_gap: 1e-1\n'
               'controller:\n  ros__parameters:\n    k1: 2.0\n')
    b = _write(tmp_path, 'b.yaml', '/estimator:\n  ros__parameters:\n    alpha: 70.0\n'
               '    camera_frame: cam\n')
    p = schema.resolve('estimator', [a])
    assert p['alpha'] == 50.0 and type(p['alpha']) is float       # integer taken as double
    assert p['max_gap'] == 0.1 and p['initial_depth'] == 3.0
    assert p['max_substep'] == schema.get('estimator', 'max_substep').default
    p = schema.resolve('estimator', [a, b], {'initial_depth': 2})
    assert (p['alpha'], p['camera_frame'], p['initial_depth']) == (70.0, 'cam', 2.0)
    p = schema.resolve('estimator', [b, a],
                       ['alpha:=60', 'estimator:odom_hold:=0.1', 'controller:k1:=9.0'])
    assert (p['alpha'], p['odom_hold'], p['camera_frame']) == (60.0, 0.1, 'cam')
    assert schema.resolve('controller', [a])['k1'] == 2.0
    assert schema.resolve('controller', [a])['control_rate'] == 20.0
    with pytest.raises(ValueError, match='has no section for controller'):
        schema.resolve('controller', [b])
    assert schema.resolve('estimator', [a], {'use_sim_time': True})['alpha'] == 50.0


def test_unknown_names_are_refused_with_the_closest_one(tmp_path):
    f = _write(tmp_path, 'mine.yaml', 'estimator:\n  ros__parameters:\n    alpah: 500\n')
    with pytest.raises(ValueError) as e:
        schema.resolve('estimator', [f])
    msg = str(e.value)
    assert "'alpah'" in msg and "did you mean 'alpha'" in msg and 'mine.yaml' in msg
    assert '\n' not in msg
    with pytest.raises(ValueError, match="'max_subtsep'.*did you mean 'max_substep'"):
        schema.resolve('estimator', overrides=['max_subtsep:=0.01'])
    g = _write(tmp_path, 'g.yaml', '/**:\n  ros__parameters:\n    bogus_name: 1\n')
    with pytest.raises(ValueError, match="unknown estimator parameter 'bogus_name'"):
        schema.resolve('estimator', [g])
    with pytest.raises(ValueError, match="no node 'estimater'.*did you mean 'estimator'"):
        schema.split_overrides(['estimater:alpha:=1.0'], ('estimator', 'line_tracker'))


def test_wrong_types_and_ranges_are_one_line_errors(tmp_path):
    for text, pattern in (('alpha: abc', "alpha must be a number, got 'abc'"),
                          ('alpha: true', 'alpha must be a number, got True'),
                          ('alpha: 0.0', r'alpha = 0 outside its range \[0.001, 1e\+06\]'),
                          ('camera_xyz: [1.0, 2.0]', 'camera_xyz must have 3 values, got 2'),
                          ('camera_frame: 3', 'camera_frame must be a string')):
        f = _write(tmp_path, 'x.yaml', f'estimator:\n  ros__parameters:\n    {text}\n')
        with pytest.raises(ValueError, match=pattern) as e:
            schema.resolve('estimator', [f])
        assert '\n' not in str(e.value) and 'x.yaml' in str(e.value)
    with pytest.raises(ValueError, match='n_lines must be an integer, got 2.0'):
        schema.resolve('sim_base', overrides={'n_lines': 2.0})
    with pytest.raises(ValueError, match='variant must be one of bounded, paper'):
        schema.resolve('controller', overrides={'variant': 'fast'})
    with pytest.raises(ValueError, match='endpoints must have a multiple of 4 values'):
        schema.resolve('line_tracker', overrides=['endpoints:=[1, 2, 3]'])
    p = schema.resolve('line_tracker', overrides=['endpoints:=[1, 2, 3, 4]'])
    assert p['endpoints'] == [1.0, 2.0, 3.0, 4.0]
    f = _write(tmp_path, 'bad.yaml', 'estimator: [\n')
    with pytest.raises(ValueError, match='cannot parse parameter file'):
        schema.resolve('estimator', [f])
    with pytest.raises(ValueError, match='cannot read parameter file'):
        schema.resolve('estimator', [str(tmp_path / 'missing.yaml')])


def test_parse_override_reads_values_as_rcl():
    assert schema.parse_override('alpha:=300') == (None, 'alpha', 300)
    assert schema.parse_override('alpha:=1e-3') == (None, 'alpha', 1e-3)
    assert schema.parse_override('line_tracker:n_lines:=2') == ('line_tracker', 'n_lines', 2)
    assert schema.parse_override('sigma_des:=[0.2, 0.4]') == (None, 'sigma_des', [0.2, 0.4])
    assert schema.parse_override('camera_frame:=cam') == (None, 'camera_frame', 'cam')
    for bad in ('alpha', 'alpha:=', ':=3'):
        with pytest.raises(ValueError, match='expected NAME:=VALUE'):
            schema.parse_override(bad)


def test_generated_yaml_comments_and_values():
    text = generate.config_yaml('estimator')
    assert '# observer gain alpha of eq. (obs_z)' in text and 'alpha: 300000.0\n' in text
    assert '[0.0001 .. 0.1, read-only]' in text
    assert all(len(line) <= generate.WIDTH for line in text.splitlines())
    assert generate._num(1e-6) == '1.0e-06' and yaml.safe_load('x: 1.0e-06')['x'] == 1e-6
    assert 'endpoints: []' in generate.config_yaml('line_tracker')

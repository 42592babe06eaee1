"""Node interfaces: every parameter documented and ranged, runtime changes, tracker topics."""

import re

from rcl_interfaces.msg import ParameterType
import pytest
from rclpy.parameter import Parameter

from active_sfm_lines.ros.nodes.controller import ControllerNode
from active_sfm_lines.ros.nodes.estimator import EstimatorNode
from active_sfm_lines.ros.nodes.line_tracker import LineTrackerNode
from active_sfm_lines.ros.nodes.sim_base import SimBaseNode

rclpy = pytest.importorskip('rclpy')

NUMERIC = (ParameterType.PARAMETER_DOUBLE, ParameterType.PARAMETER_INTEGER)


@pytest.fixture
def ctx():
    c = rclpy.Context()
    rclpy.init(context=c)
    yield c
    rclpy.try_shutdown(context=c)


@pytest.mark.parametrize('cls', [EstimatorNode, ControllerNode, SimBaseNode, LineTrackerNode])
def test_every_parameter_has_description_and_range(ctx, cls):
    node = cls(context=ctx)
    try:
        names = [n for n in node._parameters if n != 'use_sim_time']
        assert names
        for d in node.describe_parameters(names):
            assert d.description, d.name
            if d.type in NUMERIC:
                assert d.floating_point_range or d.integer_range, d.name
    finally:
        node.destroy_node()


def test_runtime_changes_applied_or_refused_with_reason(ctx):
    est, ctl = EstimatorNode(context=ctx), ControllerNode(context=ctx)
    try:
        r = est.set_parameters([Parameter('alpha', value=123.0)])[0]
        assert r.successful and est.core.alpha == 123.0
        for bad in (Parameter('alpha', value=-1.0), Parameter('alpha', value=1e9),
                    Parameter('max_substep', value=0.01)):          # read-only
            r = est.set_parameters([bad])[0]
            assert not r.successful and r.reason
        assert est.core.alpha == 123.0
        r = ctl.set_parameters([Parameter('k1', value=3.0), Parameter('speed_max', value=0.7),
                                Parameter('sigma_des', value=[0.2, 0.5])])
        assert all(x.successful for x in r)
        assert ctl.core.law.k1 == 3.0 and ctl.core.speed_max == 0.7
        assert list(ctl.core.law.sigma_des) == [0.2, 0.5]
        for bad in (Parameter('sigma_des', value=[0.5, 0.2]), Parameter('k2', value=0.0),
                    Parameter('start_speed', value=1.0), Parameter('variant', value='x')):
            r = ctl.set_parameters([bad])[0]
            assert not r.successful and r.reason, bad.name
        assert list(ctl.core.law.sigma_des) == [0.2, 0.5] and ctl.core.law.variant == 'bounded'
    finally:
        est.destroy_node()
        ctl.destroy_node()


def test_line_tracker_topics(ctx):
    node = LineTrackerNode(context=ctx)
    try:
        subs = {s.topic_name for s in node.subscriptions}
        assert {'/camera/image_raw', '/camera/camera_info'} <= subs
        assert '/lines/normals' in {p.topic_name for p in node.publishers}
    finally:
        node.destroy_node()


def test_launch_file_and_configs_are_consistent():
    """The launch file compiles; every config file names its node and only declared params."""
    import os

    import yaml

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    src = open(os.path.join(root, 'launch', 'active_sfm_lines.launch.py')).read()
    compile(src, 'active_sfm_lines.launch.py', 'exec')
    c = rclpy.Context()
    rclpy.init(context=c)
    try:
        for name, cls in (('estimator', EstimatorNode), ('controller', ControllerNode),
                          ('sim_base', SimBaseNode), ('line_tracker', LineTrackerNode)):
            with open(os.path.join(root, 'config', name + '.yaml')) as f:
                doc = yaml.safe_load(f)
            params = doc[name]['ros__parameters']
            node = cls(context=c)
            try:
                unknown = set(params) - set(node._parameters)
                assert not unknown, (name, unknown)
            finally:
                node.destroy_node()
    finally:
        rclpy.try_shutdown(context=c)


# --------------------------------------------------------------------------------------------
# The schema over the real parameter services
# --------------------------------------------------------------------------------------------

CLASSES = {'estimator': EstimatorNode, 'controller': ControllerNode, 'sim_base': SimBaseNode,
           'line_tracker': LineTrackerNode}


def _call(ex, client, request):
    assert client.wait_for_service(timeout_sec=10.0), client.srv_name
    fut = client.call_async(request)
    ex.spin_until_future_complete(fut, timeout_sec=10.0)
    assert fut.done(), client.srv_name
    return fut.result()


def _over_services(name, args=None):
    """Start node ``name`` in a fresh context; read all its parameters as ros2 param dump.

    ListParameters, then GetParameters and DescribeParameters over every name at once.
    Returns ({name: (type, value)}, {name: descriptor fields}, node attributes).
    """
    from rcl_interfaces.srv import DescribeParameters, GetParameters, ListParameters
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import parameter_value_to_python
    c = rclpy.Context()
    rclpy.init(args=args, context=c)
    try:
        node = CLASSES[name](context=c)
        probe = rclpy.create_node('param_probe', context=c)
        ex = SingleThreadedExecutor(context=c)
        ex.add_node(node)
        ex.add_node(probe)
        try:
            names = list(_call(ex, probe.create_client(ListParameters,
                                                       f'/{name}/list_parameters'),
                               ListParameters.Request()).result.names)
            got = _call(ex, probe.create_client(GetParameters, f'/{name}/get_parameters'),
                        GetParameters.Request(names=names)).values
            desc = _call(ex, probe.create_client(DescribeParameters,
                                                 f'/{name}/describe_parameters'),
                         DescribeParameters.Request(names=names)).descriptors
            # what `ros2 param dump` needs: one value per name, every one set
            assert len(got) == len(names) == len(desc) > 0
            assert all(v.type != ParameterType.PARAMETER_NOT_SET for v in got)
            values = {n: (v.type, parameter_value_to_python(v)) for n, v in zip(names, got)}
            descs = {d.name: (d.type, d.description, d.read_only, d.additional_constraints,
                              [(r.from_value, r.to_value) for r in d.floating_point_range],
                              [(r.from_value, r.to_value) for r in d.integer_range])
                     for d in desc}
            attrs = {'endpoints': getattr(node, 'endpoints', 'n/a'),
                     'unknown': node.unknown_parameters}
            return values, descs, attrs
        finally:
            ex.shutdown()
            probe.destroy_node()
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=c)


@pytest.mark.parametrize('name', list(CLASSES))
def test_bare_node_is_the_node_with_its_yaml(name):
    """Started bare or with --params-file config/<node>.yaml: the same parameters, all set."""
    from active_sfm_lines import params as schema
    from active_sfm_lines.ros.paths import config_file
    bare, bare_desc, bare_attrs = _over_services(name)
    yml, yml_desc, yml_attrs = _over_services(name, ['--ros-args', '--params-file',
                                                     config_file(name)])
    assert bare == yml
    assert bare_desc == yml_desc
    declared = set(bare) - {'use_sim_time', 'start_type_description_service'}
    assert declared == {p.name for p in schema.schema_of(name)}
    for p in schema.schema_of(name):
        t, v = bare[p.name]
        assert (list(v) if p.kind == 'double_array' else v) == p.default, p.name
        assert bare_desc[p.name][1] == p.description and bare_desc[p.name][2] == p.read_only
    assert bare_attrs['unknown'] == yml_attrs['unknown'] == []
    if name == 'line_tracker':
        # endpoints: an empty double array (not unset, not a byte array), which means LSD
        assert bare['endpoints'] == (ParameterType.PARAMETER_DOUBLE_ARRAY, [])
        assert bare_attrs['endpoints'] is None and yml_attrs['endpoints'] is None


def test_unknown_names_warned_and_integers_taken_as_doubles(ctx, tmp_path, capfd):
    f = tmp_path / 'mine.yaml'
    f.write_text('estimator:\n  ros__parameters:\n    alpah: 500.0\n    alpha: 300\n'
                 'controller:\n  ros__parameters:\n    sigma_des: [1, 2]\n    k1: 2\n'
                 'line_tracker:\n  ros__parameters:\n    endpoints: [10, 20, 30, 40]\n')
    c = rclpy.Context()
    rclpy.init(args=['--ros-args', '--params-file', str(f)], context=c)
    try:
        est, ctl, trk = (EstimatorNode(context=c), ControllerNode(context=c),
                         LineTrackerNode(context=c))
        try:
            p = est.get_parameter('alpha')
            assert p.type_ == Parameter.Type.DOUBLE and p.value == 300.0
            assert est.core.alpha == 300.0 and type(est.core.alpha) is float
            assert est.unknown_parameters == ['alpah'] and ctl.unknown_parameters == []
            p = ctl.get_parameter('sigma_des')
            assert p.type_ == Parameter.Type.DOUBLE_ARRAY and list(p.value) == [1.0, 2.0]
            assert ctl.get_parameter('k1').value == 2.0 and ctl.core.law.k1 == 2.0
            assert trk.get_parameter('endpoints').type_ == Parameter.Type.DOUBLE_ARRAY
            assert trk.endpoints.shape == (1, 2, 2)
            # at run time too (ros2 param set /estimator alpha 500 sends an integer)
            r = est.set_parameters([Parameter('alpha', value=500)])[0]
            assert r.successful and est.core.alpha == 500.0
            assert est.get_parameter('alpha').type_ == Parameter.Type.DOUBLE
            r = ctl.set_parameters([Parameter('sigma_des', value=[1, 3])])[0]
            assert r.successful and list(ctl.core.law.sigma_des) == [1.0, 3.0]
        finally:
            for n in (est, ctl, trk):
                n.destroy_node()
    finally:
        rclpy.try_shutdown(context=c)
    err = capfd.readouterr().err
    assert "unknown estimator parameter 'alpah'" in err and "did you mean 'alpha'" in err
    node = EstimatorNode(context=ctx, parameter_overrides=[Parameter('max_subtsep', value=0.01)])
    try:
        assert node.unknown_parameters == ['max_subtsep']
    finally:
        node.destroy_node()
    assert "did you mean 'max_substep'" in capfd.readouterr().err


def test_bad_parameter_values_are_one_line_errors(ctx, tmp_path, capfd):
    from active_sfm_lines.ros.nodes.common import run
    for text, pattern in (('alpha: abc', "estimator parameter alpha must be a number, got 'abc'"),
                          ('alpha: 0.0', 'estimator parameter alpha = 0 outside its range'),
                          ('camera_xyz: [0.0, 0.3]', 'camera_xyz must have 3 values')):
        f = tmp_path / 'bad.yaml'
        f.write_text(f'estimator:\n  ros__parameters:\n    {text}\n')
        c = rclpy.Context()
        rclpy.init(args=['--ros-args', '--params-file', str(f)], context=c)
        try:
            with pytest.raises(ValueError, match=pattern):
                EstimatorNode(context=c)
        finally:
            rclpy.try_shutdown(context=c)
        capfd.readouterr()
        assert run(EstimatorNode, ['--ros-args', '--params-file', str(f)]) == 2
        err = capfd.readouterr().err.strip()
        assert err.startswith('estimator: cannot start: ') and 'Traceback' not in err
        assert len(err.splitlines()) == 1 and re.search(pattern, err), err
    f.write_text('estimator: [\n')            # rcl cannot parse it (and logs that itself)
    assert run(EstimatorNode, ['--ros-args', '--params-file', str(f)]) == 2
    err = capfd.readouterr().err.strip()
    assert err.splitlines()[-1].startswith('estimator: cannot start: ')
    assert 'Traceback' not in err


def test_sim_base_cmd_timeout_changes_at_run_time(ctx):
    node = SimBaseNode(context=ctx)
    try:
        assert node.cmd_timeout == 0.5
        assert node.set_parameters([Parameter('cmd_timeout', value=2)])[0].successful
        assert node.cmd_timeout == 2.0
        assert not node.set_parameters([Parameter('lag', value=0.2)])[0].successful
    finally:
        node.destroy_node()

"""Malformed input on every subscribed topic: dropped, and nothing non-finite published.

Real rclpy, one process: the bad messages are logged (throttled) and dropped, and the nodes
keep running. On simulated time (:class:`stepping.Stepper`): the clock follows the stamps of
the stream and every message is handled before the next one is published, so nothing
depends on how fast the machine is.

estimator and controller get a valid stream (a passive motion of the simulated world) with
bad messages interleaved on lines/normals, odom and lines/estimates; sim_base gets bad
cmd_vel. Every message the nodes publish is checked.
"""

import math

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
import numpy as np
import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import Header
from visualization_msgs.msg import MarkerArray

from active_sfm_lines.ros import msgs
from active_sfm_lines.ros.nodes.common import OUT_QOS, SENSOR_QOS
from active_sfm_lines.ros.nodes.controller import ControllerNode
from active_sfm_lines.ros.nodes.estimator import EstimatorNode
from active_sfm_lines.ros.nodes.sim_base import SimBaseNode
from active_sfm_lines.ros.stepping import isolated_context, Stepper
from active_sfm_lines.sim.world import SimWorld

rclpy = pytest.importorskip('rclpy')

CAM, BASE = 'camera_optical_frame', 'base_link'


def _cloud_raw(header, fields, rows):
    """PointCloud2 with float64 ``fields`` + uint32 id, values not validated (may be NaN)."""
    dt = np.dtype([(f, '<f8') for f in fields] + [('id', '<u4')])
    arr = np.zeros(len(rows), dt)
    for j, r in enumerate(rows):
        for f, v in zip(fields, r[:-1]):
            arr[j][f] = v
        arr[j]['id'] = r[-1]
    pf = [PointField(name=n, offset=dt.fields[n][1], count=1,
                     datatype=PointField.UINT32 if n == 'id' else PointField.FLOAT64)
          for n in dt.names]
    return PointCloud2(header=header, height=1, width=len(rows), fields=pf,
                       is_bigendian=False, point_step=dt.itemsize,
                       row_step=dt.itemsize * len(rows), data=arr.tobytes(), is_dense=True)


T0 = 1000.0          # the stream's first stamp, and the simulated clock then


def _stamp(t):
    return msgs.sec_to_stamp(T0 + t)


def _odom(t, v, w, child=BASE):
    m = Odometry(header=Header(stamp=_stamp(t), frame_id='odom'), child_frame_id=child)
    m.pose.pose.orientation.w = 1.0
    tw = m.twist.twist
    tw.linear.x, tw.linear.y, tw.linear.z = (float(x) for x in v)
    tw.angular.x, tw.angular.y, tw.angular.z = (float(x) for x in w)
    return m


class Harness(Node):
    """Publishes inputs and checks every output of the nodes under test."""

    def __init__(self, context):
        super().__init__('bad_input_harness', context=context)
        self.pub_n = self.create_publisher(PointCloud2, 'lines/normals', OUT_QOS)
        self.pub_o = self.create_publisher(Odometry, 'odom', OUT_QOS)
        self.pub_e = self.create_publisher(PointCloud2, 'lines/estimates', OUT_QOS)
        self.pub_c = self.create_publisher(Twist, 'sim/cmd_vel', OUT_QOS)
        self.bad = []
        self.count = {'estimates': 0, 'markers': 0, 'status': 0, 'cmd_vel': 0, 'sim_odom': 0}
        self.last_status = {}
        self.create_subscription(PointCloud2, 'lines/estimates', self._est, OUT_QOS)
        self.create_subscription(MarkerArray, 'lines/markers', self._markers, OUT_QOS)
        self.create_subscription(DiagnosticArray, 'active_sfm/status', self._status, OUT_QOS)
        self.create_subscription(Twist, 'cmd_vel', self._cmd, SENSOR_QOS)
        self.create_subscription(Odometry, 'sim/odom', self._sim_odom, SENSOR_QOS)
        self.create_subscription(PointCloud2, 'sim/lines/normals',
                                 lambda m: self._parse(msgs.cloud_to_normals, m), OUT_QOS)
        self.create_subscription(PointCloud2, 'sim/ground_truth/lines',
                                 lambda m: self._parse(msgs.cloud_to_estimates, m), OUT_QOS)

    def _finite(self, what, values):
        if not np.all(np.isfinite(np.asarray(values, float))):
            self.bad.append(what)

    def _est(self, m):
        if m.header.frame_id == 'harness':
            return                 # our own (bad) input to the controller
        self.count['estimates'] += 1
        try:
            msgs.cloud_to_estimates(m)
        except ValueError as exc:
            self.bad.append(f'estimates: {exc}')

    def _markers(self, m):
        self.count['markers'] += 1
        for mk in m.markers:
            self._finite('markers', [[p.x, p.y, p.z] for p in mk.points] or [0.0])

    def _status(self, m):
        self.count['status'] += 1
        for st in m.status:
            for kv in st.values:
                if any(s in kv.value.lower() for s in ('nan', 'inf')):
                    self.bad.append(f'status {st.name} {kv.key}={kv.value}')
        if m.status and m.status[0].name == 'estimator':
            self.last_status = {kv.key: kv.value for kv in m.status[0].values}

    def _cmd(self, m):
        self.count['cmd_vel'] += 1
        self._finite('cmd_vel', [m.linear.x, m.linear.y, m.linear.z, m.angular.x,
                                 m.angular.y, m.angular.z])

    def _sim_odom(self, m):
        self.count['sim_odom'] += 1
        p, tw = m.pose.pose, m.twist.twist
        self._finite('sim odom', [p.position.x, p.position.y, p.orientation.z,
                                  p.orientation.w, tw.linear.x, tw.linear.y, tw.angular.z])

    def _parse(self, parser, m):
        try:            # the parsers raise on non-finite values
            parser(m)
        except ValueError as exc:
            self.bad.append(f'sim cloud: {exc}')


def _bad_normals(t, h):
    hdr = Header(stamp=_stamp(t), frame_id=CAM)
    good = [list(h[0]) + [0]]
    return [
        _cloud_raw(hdr, 'xyz', [[math.nan, 0, 1, 0]]),
        _cloud_raw(hdr, 'xyz', [[math.inf, 0, 1, 0]]),
        _cloud_raw(hdr, 'xyz', [[0.0, 0.0, 0.0, 0]]),
        _cloud_raw(hdr, 'xy', [[0.0, 1.0, 0]]),                       # missing field z
        _cloud_raw(Header(stamp=_stamp(t), frame_id='base_link'), 'xyz', good),   # wrong frame
        _cloud_raw(hdr, 'xyz', [[0.0, 0.0, 2.0, 0]]),                 # not unit
        _cloud_raw(hdr, 'xyz', good + good),                          # duplicate ids
        PointCloud2(header=hdr, height=1, width=5, point_step=28, row_step=140),  # no data
        _cloud_raw(Header(stamp=Time(sec=5, nanosec=0), frame_id=CAM), 'xyz', good),  # old
    ]


def _bad_odom(t):
    return [_odom(t, [math.nan, 0, 0], [0, 0, 0]), _odom(t, [0, 0, 0], [0, 0, math.inf]),
            _odom(t, [0.1, 0, 0], [0, 0, 0], child='odom'), _odom(t, [1e12, 0, 0], [0, 0, 0]),
            _odom(t - 0.5, [0.1, 0, 0], [0, 0, 0])]                  # out of order


def _bad_estimates(t):
    hdr = Header(stamp=_stamp(t), frame_id='harness')
    return [_cloud_raw(hdr, ['dx', 'dy', 'dz', 'hx', 'hy', 'hz', 'l'],
                       [[1, 0, 0, 0, 1, 0, math.nan, 0]]),
            _cloud_raw(hdr, 'xyz', [[0, 0, 1, 0]]),                   # wrong layout
            _cloud_raw(hdr, ['dx', 'dy', 'dz', 'hx', 'hy', 'hz', 'l'],
                       [[1, 0, 0, 0, 1, 0, -1.0, 0]])]                # negative depth


def test_bad_input_is_dropped_and_nothing_non_finite_is_published():
    ctx = isolated_context()
    nodes, stepper = [], None
    try:
        h = Harness(ctx)
        # a long id_timeout, so that the 10 s gap resets the intervals instead of dropping
        # the tracks; the controller accepts any frame, so that the bad estimates (frame
        # 'harness', told apart from the estimator's) reach its parser
        est = EstimatorNode(context=ctx, parameter_overrides=[
            Parameter('id_timeout', value=20.0), Parameter('aux_period', value=0.0)])
        ctl = ControllerNode(context=ctx, parameter_overrides=[Parameter('camera_frame',
                                                                         value='')])
        # a sim_base in its own namespace, fed with bad cmd_vel
        sim = SimBaseNode(context=ctx, cli_args=['--ros-args', '-r', '__ns:=/sim'])
        nodes = [h, est, ctl, sim]
        stepper = Stepper(ctx, nodes, t0=T0)
        world = SimWorld(n_lines=2, seed=1)
        world.set_command([0.1, 0.2, 0.1])

        def spin():
            stepper.settle()          # every message published so far handled

        t, k, gap = 0.0, 0, 0.0
        while k < 240:
            t = k / 30 + gap
            k += 1
            stepper.run((T0 + t) - stepper.now_ns * 1e-9)     # the clock to the stamp
            world.advance(t)
            h.pub_o.publish(_odom(t, *world.odom_twist()))
            ids, nh = world.normals()
            h.pub_n.publish(msgs.normals_to_cloud(Header(stamp=_stamp(t), frame_id=CAM),
                                                  ids, nh))
            spin()
            if k % 10 == 5:
                # one at a time: the best-effort subscriptions keep only the newest few
                for m in _bad_normals(t, nh):
                    h.pub_n.publish(m)
                    spin()
                for m in _bad_odom(t):
                    h.pub_o.publish(m)
                    spin()
                for m in _bad_estimates(t):
                    h.pub_e.publish(m)
                    spin()
                h.pub_n.publish(msgs.normals_to_cloud(Header(stamp=_stamp(t), frame_id=CAM),
                                                      ids, nh))    # duplicate stamp
                for c in ([math.nan, 0, 0], [0, math.inf, 0], [0, 0, -math.inf], [1e30, 0, 0]):
                    tw = Twist()
                    tw.linear.x, tw.linear.y, tw.angular.z = (float(x) for x in c)
                    h.pub_c.publish(tw)
                    spin()
            if k == 120:
                gap = 10.0      # a 10 s gap in the stamps of both streams
        spin()
        print(f'published by the nodes: {h.count}; estimator status {h.last_status}')
        assert not h.bad, h.bad[:5]
        # everything kept running and published
        assert h.count['estimates'] > 200 and h.count['markers'] > 200, h.count
        assert h.count['cmd_vel'] > 50 and h.count['sim_odom'] > 50, h.count
        assert int(h.last_status['dropped_messages']) > 100
        assert int(h.last_status['interval_resets']) >= 1     # the 10 s gap
        assert est.core.observer.obs.n_lines == 2 and est.core.filter.n_lines == 2
        assert np.all(np.isfinite(sim.world.u)) and np.all(np.isfinite(sim.world.p))
    finally:
        if stepper is not None:
            stepper.shutdown()
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown(context=ctx)

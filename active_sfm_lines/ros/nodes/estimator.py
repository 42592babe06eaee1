"""estimator node: odometry + line normals -> binormalized Plücker estimates per track id.

Subscribes ``lines/normals`` (PointCloud2) and ``odom`` (nav_msgs/Odometry, twist in
base_link); publishes ``lines/estimates`` (PointCloud2, stamp and frame of the normals),
``lines/markers`` and ``active_sfm/status`` (at most 10 Hz), and its summary on
``/diagnostics`` (1 Hz). All the work is done by
:class:`active_sfm_lines.estimator.Estimator`; see docs/nodes.md.
"""

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from nav_msgs.msg import Odometry
import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2
from visualization_msgs.msg import MarkerArray

from .common import (clock_seconds, declare_node, extrinsic, NORMALS_QOS, OUT_QOS, result,
                     run, SENSOR_QOS, TimeJumps, warn_dropped)
from .. import msgs
from ... import params as schema
from ...core.methods import MethodEstimator
from ...core.timegate import TimeGate
from ..diagnostics import NodeDiagnostics, OK, StampThrottle, WARN
from ..estimator_io import handle_clock_jump, handle_normals, handle_odom, STREAMS

#: numeric parameters of the core that can be changed at run time, with their ranges (and
#: ``method``, a string, also changeable at run time)
RANGES = {p.name: (p.lo, p.hi) for p in schema.ESTIMATOR_CORE
          if not p.read_only and p.lo is not None}


class EstimatorNode(Node):

    NODE_NAME = 'estimator'

    def __init__(self, **kwargs):
        """Create the node; ``kwargs`` go to rclpy.node.Node (e.g. parameter_overrides)."""
        super().__init__(self.NODE_NAME, **kwargs)
        v = declare_node(self, self.NODE_NAME)
        self.camera_frame, self.base_frame = v['camera_frame'], v['base_frame']
        self.half_length, self.aux_period = v['marker_half_length'], v['aux_period']
        self.t_aux = None
        self.core = MethodEstimator(extrinsic(v),
                                    **{q.name: v[q.name] for q in schema.ESTIMATOR_CORE})
        self.gate = TimeGate(STREAMS, v['max_future'], v['max_backward'])
        self.time_jumps = TimeJumps(self, self.gate, self._on_clock_back)
        self.add_on_set_parameters_callback(self._on_set)
        self.pub_est = self.create_publisher(PointCloud2, 'lines/estimates', OUT_QOS)
        self.pub_markers = self.create_publisher(MarkerArray, 'lines/markers', OUT_QOS)
        self.pub_status = self.create_publisher(DiagnosticArray, 'active_sfm/status', OUT_QOS)
        self.create_subscription(PointCloud2, 'lines/normals', self._on_normals, NORMALS_QOS)
        self.create_subscription(Odometry, 'odom', self._on_odom, SENSOR_QOS)
        self.dropped = 0
        self.n_normals, self.n_reported, self.last_result = 0, 0, None
        self.status_limit = StampThrottle()
        self.diagnostics = NodeDiagnostics(self, 'line estimation', self._diagnostics, OUT_QOS)
        self.get_logger().info(f'estimator ready (method {self.core.method}, alpha '
                               f'{self.core.alpha:g})')

    def _on_set(self, params):
        kw = {}
        for prm in params:
            if prm.name in ('method', 'gain_schedule'):
                kw[prm.name] = prm.value
            elif prm.name in RANGES:
                kw[prm.name] = float(prm.value)
            elif prm.name == 'marker_half_length':
                if not prm.value > 0:
                    return result(False, 'marker_half_length must be > 0')
            elif prm.name == 'aux_period':
                self.aux_period = float(prm.value)
        gate = {p.name: float(p.value) for p in params
                if p.name in ('max_future', 'max_backward')}
        try:
            self.gate.set_params(**gate)
            self.core.set_params(**kw)
        except ValueError as exc:
            return result(False, str(exc))
        for prm in params:
            if prm.name == 'marker_half_length':
                self.half_length = float(prm.value)
        if kw:
            self.get_logger().info(f'parameters changed: {kw}')
        return result(True)

    def _drop(self, what, exc):
        self.dropped += 1
        warn_dropped(self, what, exc)

    def _on_clock_back(self, now):
        if handle_clock_jump(self.core, self.gate, now):
            self.time_jumps.log_reset('estimator reset, buffers and tracks dropped')

    def _gated(self, handle, msg, frame):
        n = self.gate.resets
        try:
            return handle(self.core, msg, frame, self.gate, clock_seconds(self))
        finally:
            if self.gate.resets != n:
                self.time_jumps.log_reset('estimator reset, buffers and tracks dropped')

    def _on_odom(self, msg):
        try:
            self._gated(handle_odom, msg, self.base_frame)
        except ValueError as exc:
            self._drop('odometry', exc)

    def _on_normals(self, msg):
        try:
            est, t, r = self._gated(handle_normals, msg, self.camera_frame)
        except ValueError as exc:
            self._drop('normals', exc)
            return
        self.pub_est.publish(est)        # first: the estimate's latency is what matters
        self.n_normals, self.last_result = self.n_normals + 1, r
        aux = self.t_aux is None or not (0 <= t - self.t_aux < self.aux_period)
        # the per-line detail at most 10 Hz of stamps, and not more often than the markers
        detail = self.status_limit.due(msg.header.stamp, self.aux_period)
        if aux or detail:
            try:
                markers = (msgs.lines_to_markers(msg.header, r['ids'], r['d'], r['h'], r['l'],
                                                 'estimated', (0.1, 0.4, 1.0, 1.0),
                                                 half_length=self.half_length)
                           if aux else None)
                status = self._status(msg.header, r) if detail else None
            except ValueError as exc:
                self._drop('normals (markers, status)', exc)
                return
            if aux:
                self.t_aux = t
                self.pub_markers.publish(markers)
            if detail:
                self.pub_status.publish(status)

    def _status(self, header, r):
        per_line = []
        for j, i in enumerate(r['ids'].tolist()):
            s2 = np.where(np.isfinite(r['sigma2'][j]), r['sigma2'][j], 0.0)
            lvl = DiagnosticStatus.WARN if r['failed'][j] else DiagnosticStatus.OK
            per_line.append({'id': int(i), 'level': lvl,
                             'message': 'converged' if r['converged'][j] else 'estimating',
                             'sigma2': s2, 'innovation': float(r['innovation'][j]),
                             'depth': float(r['l'][j]), 'gain': float(r['gain'][j]),
                             'converged': bool(r['converged'][j]),
                             'interval_reset': bool(r['reset'][j]),
                             # the filter's uncertainty (it runs with either method)
                             'std_max': float(r['std_max'][j]),
                             'info_eig': np.asarray(r['info_eig'][j], float),
                             'depth_std': float(r['sigma_l'][j]),
                             'gate_rejected': bool(r['rejected'][j])})
        return msgs.status_array(header, 'estimator', 'active_sfm_lines', per_line,
                                 values={'method': self.core.method,
                                         'alpha': self.core.alpha,
                                         'alpha_final': self.core.alpha_final,
                                         'interval_resets': self.core.resets,
                                         'observer_restarts': self.core.observer.restarts,
                                         'filter_twist_scale': self.core.filter.twist_scale,
                                         'dropped_messages': self.dropped})

    def _diagnostics(self):
        """Summary for /diagnostics: WARN without normals since the last report."""
        fresh, self.n_reported = self.n_normals - self.n_reported, self.n_normals
        r = self.last_result
        n = 0 if r is None else len(r['ids'])
        conv = 0 if r is None else int(np.count_nonzero(r['converged']))
        failed = 0 if r is None else int(np.count_nonzero(r['failed']))
        values = {'lines': n, 'converged': conv, 'failed': failed,
                  'normals_received': self.n_normals, 'dropped_messages': self.dropped,
                  'interval_resets': self.core.resets, 'alpha': self.core.alpha,
                  'method': self.core.method}
        if not fresh:
            return WARN, ('no normals for a period' if self.n_normals
                          else 'waiting for normals'), values
        if failed:
            return WARN, f'{failed} of {n} line(s) failed', values
        return OK, f'estimating {n} line(s), {conv} converged', values


def main(args=None):
    return run(EstimatorNode, args)


if __name__ == '__main__':
    main()

"""estimator node: odometry + line normals -> binormalized Plücker estimates per track id.

Subscribes ``lines/normals`` (PointCloud2) and ``odom`` (nav_msgs/Odometry, twist in
base_link); publishes ``lines/estimates`` (PointCloud2, stamp and frame of the normals),
``lines/markers`` and ``active_sfm/status``. All the work is done by
:class:`active_sfm_lines.estimator.Estimator`; see docs/nodes.md.
"""

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from nav_msgs.msg import Odometry
import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2
from visualization_msgs.msg import MarkerArray

from .common import (declare, declare_extrinsic, NORMALS_QOS, OUT_QOS, result, run,
                     SENSOR_QOS, warn_dropped)
from .. import msgs
from ..estimator import Estimator
from ..estimator_messages import handle_normals, handle_odom

#: parameters that can be changed at run time, with their ranges
RANGES = {'alpha': (1e-3, 1e6), 'initial_depth': (0.05, 100.0), 'id_timeout': (0.01, 60.0),
          'max_gap': (0.001, 10.0), 'odom_hold': (0.0, 1.0), 'alpha_final': (0.0, 1e6),
          'alpha_info': (1e-6, 1e6)}


class EstimatorNode(Node):

    def __init__(self, **kwargs):
        """Create the node; ``kwargs`` go to rclpy.node.Node (e.g. parameter_overrides)."""
        super().__init__('estimator', **kwargs)
        ext = declare_extrinsic(self)
        p = {}
        p['alpha'] = declare(self, 'alpha', 2000.0, 'observer gain alpha of eq. (obs_z)',
                             *RANGES['alpha'])
        p['alpha_final'] = declare(self, 'alpha_final', 0.0,
                                   'gain schedule: alpha of a line decays to this value '
                                   '(0 = constant alpha)', *RANGES['alpha_final'])
        p['alpha_info'] = declare(self, 'alpha_info', 0.5,
                                  'gain schedule: excitation int sigma_1^2 dt over which the '
                                  'gain decays by 1/e', *RANGES['alpha_info'])
        p['initial_depth'] = declare(self, 'initial_depth', 1.0,
                                     'depth (m) of the initial guess chi_hat of a new line',
                                     *RANGES['initial_depth'])
        p['id_timeout'] = declare(self, 'id_timeout', 1.0,
                                  'drop a line id unseen for this long (s, stamp time)',
                                  *RANGES['id_timeout'])
        p['max_gap'] = declare(self, 'max_gap', 0.5,
                               'longest measurement interval (s) integrated; longer gaps '
                               '(normals or odometry) restart the interval', *RANGES['max_gap'])
        p['odom_hold'] = declare(self, 'odom_hold', 0.05,
                                 'hold the newest odometry twist this long (s) past its stamp',
                                 *RANGES['odom_hold'])
        max_substep = declare(self, 'max_substep', 0.005, 'longest RK4 sub-step (s)',
                              1e-4, 0.1, read_only=True)
        smoothing = declare(self, 'odom_smoothing', 0.0,
                            'low-pass time constant (s) on odometry twists, 0 = off',
                            0.0, 5.0, read_only=True)
        self.camera_frame = declare(self, 'camera_frame', 'camera_optical_frame',
                                    'required frame_id of lines/normals (empty: any)',
                                    read_only=True)
        self.base_frame = declare(self, 'base_frame', 'base_link',
                                  'required child_frame_id of odom (empty: any)',
                                  read_only=True)
        self.half_length = declare(self, 'marker_half_length', 1.0,
                                   'half length (m) of the line segments drawn in lines/markers',
                                   0.01, 100.0)
        self.aux_period = declare(self, 'aux_period', 0.1,
                                  'publish lines/markers and active_sfm/status at most once '
                                  'per this stamp interval (s); 0 = with every estimate',
                                  0.0, 10.0)
        self.t_aux = None
        self.core = Estimator(ext, max_substep=max_substep, odom_smoothing=smoothing, **p)
        self.add_on_set_parameters_callback(self._on_set)
        self.pub_est = self.create_publisher(PointCloud2, 'lines/estimates', OUT_QOS)
        self.pub_markers = self.create_publisher(MarkerArray, 'lines/markers', OUT_QOS)
        self.pub_status = self.create_publisher(DiagnosticArray, 'active_sfm/status', OUT_QOS)
        self.create_subscription(PointCloud2, 'lines/normals', self._on_normals, NORMALS_QOS)
        self.create_subscription(Odometry, 'odom', self._on_odom, SENSOR_QOS)
        self.dropped = 0
        self.get_logger().info(f'estimator ready (alpha {self.core.alpha:g})')

    def _on_set(self, params):
        kw = {}
        for prm in params:
            if prm.name in RANGES:
                kw[prm.name] = float(prm.value)
            elif prm.name == 'marker_half_length':
                if not prm.value > 0:
                    return result(False, 'marker_half_length must be > 0')
            elif prm.name == 'aux_period':
                self.aux_period = float(prm.value)
        try:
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

    def _on_odom(self, msg):
        try:
            handle_odom(self.core, msg, self.base_frame)
        except ValueError as exc:
            self._drop('odometry', exc)

    def _on_normals(self, msg):
        try:
            est, t, r = handle_normals(self.core, msg, self.camera_frame)
        except ValueError as exc:
            self._drop('normals', exc)
            return
        self.pub_est.publish(est)        # first: the estimate's latency is what matters
        if self.t_aux is None or not (0 <= t - self.t_aux < self.aux_period):
            try:
                markers = msgs.lines_to_markers(msg.header, r['ids'], r['d'], r['h'], r['l'],
                                                'estimated', (0.1, 0.4, 1.0, 1.0),
                                                half_length=self.half_length)
                status = self._status(msg.header, r)
            except ValueError as exc:
                self._drop('normals (markers, status)', exc)
                return
            self.t_aux = t
            self.pub_markers.publish(markers)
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
                             'interval_reset': bool(r['reset'][j])})
        return msgs.status_array(header, 'estimator', 'active_sfm_lines', per_line,
                                 values={'alpha': self.core.alpha,
                                         'alpha_final': self.core.alpha_final,
                                         'interval_resets': self.core.resets,
                                         'dropped_messages': self.dropped})


def main(args=None):
    run(EstimatorNode, args)


if __name__ == '__main__':
    main()

"""Offline replay of a rosbag2 bag through the estimator, without DDS.

``active-sfm-lines replay BAG`` reads ``odom`` and ``lines/normals`` (or ``camera/image_raw``
with ``camera/camera_info``, then the moving-edges tracker turns the images into normals
first), runs :class:`active_sfm_lines.estimator.Estimator` -- the core the ``estimator`` node
runs -- on every message in the bag's order (log time, i.e. the order a recorder received
them), as fast as it can, and writes into ``--output``:

* ``estimates/``: a bag with ``lines/estimates`` (the node's layout; header = that of the
  normals used, log time = the normals' log time in the input bag); from images also the
  tracker's ``lines/normals`` and ``lines/segments`` (the line_tracker node's layouts);
* with ``--overlays DIR`` (images): an overlay PNG per image (sites by state, segments, ids);
* ``line_<id>.csv``: per line stamp, estimate, chi, eigenvalues, innovation, gain, flags,
  and the error against ``ground_truth/lines`` when the bag has it;
* ``states.png``, ``errors.png`` (with ground truth), ``eigenvalues.png``, ``velocities.png``;
* ``summary.md`` (the table printed) and ``summary.json`` (the ``--json`` summary).

Messages are converted exactly as the node converts them (frame checks, ``msgs`` parsers,
:meth:`Estimator.add_odom` / :meth:`Estimator.add_normals`, ``msgs.estimates_to_cloud``),
and the Estimator is built from the parameters the node declares, layered as ROS layers them
(schema defaults, then each ``--params-file``, then ``-p NAME:=VALUE``;
:func:`estimator_params`), so a replay reproduces what the live node published.

The output is written into a hidden temporary sibling directory and renamed at the end: an
interrupted or failed replay leaves nothing behind.
"""

import os
from pathlib import Path
import time

import numpy as np

from ..core import metrics
from ..ros import msgs
from .. import params as schema
from . import outputs
from .bagio import BagError, BagReader
from ..core.extrinsic import Extrinsic
from ..core.methods import MethodEstimator
from ..core.timegate import TimeGate
from ..ros.estimator_io import handle_normals, handle_odom, STREAMS
from ..ros.paths import config_file

__all__ = ['estimator_params', 'make_estimator', 'default_params_file', 'NodeCore',
           'tracker_params', 'TrackerCore',
           'ReplayResult', 'replay_bag', 'replay', 'TOPICS']

#: Default topic names (relative, as the nodes use them) and their types.
TOPICS = {
    'odom': ('odom', 'nav_msgs/msg/Odometry'),
    'normals': ('lines/normals', 'sensor_msgs/msg/PointCloud2'),
    'image': ('camera/image_raw', 'sensor_msgs/msg/Image'),
    'camera_info': ('camera/camera_info', 'sensor_msgs/msg/CameraInfo'),
    'truth': ('ground_truth/lines', 'sensor_msgs/msg/PointCloud2'),
    'estimates': ('lines/estimates', 'sensor_msgs/msg/PointCloud2'),
}

# --------------------------------------------------------------------------------------------
# Parameters
# --------------------------------------------------------------------------------------------


def default_params_file(node='estimator'):
    """Return the path of the package's config/<node>.yaml (see :func:`paths.config_file`).

    The file holds the node's declared defaults (it is generated from the schema), so a
    replay without ``--params-file`` runs with the same values.
    """
    return config_file(node)


def _files(params_files):
    """None, '' or False: no file; one path; or a sequence of paths (applied in order)."""
    if not params_files:
        return []
    if isinstance(params_files, (str, os.PathLike)):
        return [os.fspath(params_files)]
    return [os.fspath(f) for f in params_files]


def estimator_params(params_files=(), overrides=None):
    """Estimator node parameters as the node would get them, without ROS.

    The schema's defaults (:data:`params.ESTIMATOR`, what the node declares), then each of
    ``params_files`` in order (sections ``/**`` and ``estimator``), then ``overrides``
    ({name: value} or ``NAME:=VALUE`` strings); see :func:`params.resolve`.

    :raises ValueError: one line: unreadable file, unknown name (with the closest known
        one), wrong type, value out of range.
    """
    return schema.resolve('estimator', _files(params_files), overrides)


def make_estimator(params, both=True):
    """Build the core the node builds from the same parameters (see nodes/estimator.py).

    ``both`` False: only the core of ``method`` runs (same estimates, half the cost).
    """
    ext = Extrinsic.from_rpy(list(params['camera_xyz']), list(params['camera_rpy']))
    return MethodEstimator(ext, both=both,
                           **{q.name: params[q.name] for q in schema.ESTIMATOR_CORE})


class NodeCore:
    """The estimator node's message handling, without rclpy: messages in, estimates out.

    Calls the same :mod:`estimator_io` functions as ``EstimatorNode``, with the same time
    rules (:class:`timegate.TimeGate`; offline there is no clock, so a future stamp is one
    ahead of the other input's newest stamp); rejected input is counted (and the first
    reasons kept) instead of logged, and so are the resets of time going back
    (``gate.resets``, ``time_events``).
    """

    def __init__(self, params, both=True):
        """Build the core from estimator parameters (:func:`estimator_params`)."""
        self.params = dict(params)
        self.core = make_estimator(params, both)
        self.camera_frame = params['camera_frame']
        self.base_frame = params['base_frame']
        self.gate = TimeGate(STREAMS, params['max_future'], params['max_backward'])
        self.dropped = {'odometry': 0, 'normals': 0}
        self.reasons = {}
        self.time_events = []          # one line per reset (time went back)

    def _gated(self, handle, msg, frame):
        n = self.gate.resets
        try:
            return handle(self.core, msg, frame, self.gate)
        finally:
            if self.gate.resets != n:
                self.time_events.append(self.gate.last_event)

    def _drop(self, what, exc):
        self.dropped[what] += 1
        self.reasons.setdefault(what, str(exc))

    def on_odom(self, msg):
        """Handle a nav_msgs/Odometry; return (stamp, v, w) or None if dropped."""
        try:
            return self._gated(handle_odom, msg, self.base_frame)
        except ValueError as exc:
            self._drop('odometry', exc)
            return None

    def on_normals(self, msg):
        """Handle a lines/normals PointCloud2; return (estimates cloud, t, result) or None."""
        try:
            return self._gated(handle_normals, msg, self.camera_frame)
        except ValueError as exc:
            self._drop('normals', exc)
            return None


#: The methods a replay can report: the node's two and the batch fit of the whole bag.
REPLAY_METHODS = ('observer', 'filter', 'batch')


# --------------------------------------------------------------------------------------------
# Replay
# --------------------------------------------------------------------------------------------

class ReplayResult:
    """Everything a replay produced (in memory)."""

    def __init__(self):
        """Empty result."""
        self.est = []          # (log_ns, cloud, t, result dict)
        self.odom = []         # (t, vx, vy, vz, wx, wy, wz) accepted odometry, base_link
        self.truth = {}        # stamp -> (ids, d, l, h)
        self.input = None      # 'normals' or 'images'
        self.counts = {}       # messages read per role
        self.dropped = {}
        self.reasons = {}
        self.tracker = {}      # image mode: frames, frames without lines, init frame
        self.wall = 0.0        # seconds spent in the replay loop
        self.bag_duration = 0.0
        self.id_map = {}       # image mode: tracker id -> ground-truth id
        self.lines = []        # image mode: (log_ns, lines/normals cloud, lines/segments cloud)
        self.time_resets = []  # why the estimator was reset (time went back), in order
        self.normals = []      # with keep: accepted normals (t, ids, h) as the core got them
        self.alt = {}          # with keep: {'observer'|'filter': [(log_ns, None, t, result)]}
        self.method = None     # method of ``est``: 'observer', 'filter' or 'batch'

    def t_ref(self):
        """Time origin: the first ground-truth stamp, else the first estimate's stamp."""
        if self.truth:
            return min(self.truth)
        return self.est[0][2] if self.est else 0.0

    def series(self, est=None):
        """Per id dict of arrays: t (relative), stamp, d, l, h, chi, sigma2, innovation, ...

        ``est``: entries (log_ns, cloud, t, result) (default :attr:`est`, the published ones;
        e.g. ``self.alt['filter']``).
        """
        rows = {}
        for _, _, t, r in (self.est if est is None else est):
            for j, i in enumerate(r['ids'].tolist()):
                rows.setdefault(int(i), []).append((t, j, r))
        t0 = self.t_ref()
        out = {}
        for i, items in rows.items():
            s = {'stamp': np.array([t for t, _, _ in items])}
            s['t'] = s['stamp'] - t0
            for key in ('d', 'l', 'h', 'chi', 'sigma2', 'innovation', 'gain', 'converged',
                        'reset', 'failed', 'std_max'):
                s[key] = np.array([r[key][j] if key in r else np.nan for _, j, r in items])
            s['error'] = self._errors(i, s)
            out[i] = s
        return out

    def _errors(self, i, s):
        if not self.truth:
            return None
        id_map = self.id_map if self.input == 'images' else None
        err = np.array([metrics.truth_errors(self.truth, t, [i], [d], [l], [h], id_map)[0]
                        for t, d, l, h in zip(s['stamp'].tolist(), s['d'], s['l'], s['h'])])
        return err if np.isfinite(err).any() else None


def _match_truth(res):
    """Image mode: give each tracker id the ground-truth id whose normal is the closest."""
    first = {}
    for _, _, t, r in res.est:
        if t not in res.truth:
            continue
        for j, i in enumerate(r['ids'].tolist()):
            first.setdefault(int(i), (t, r['h'][j]))
    res.id_map.update(metrics.assign_ids(first, res.truth))


def _remap_arg(remap):
    if remap is None:
        return {}
    if isinstance(remap, dict):
        return dict(remap)
    out = {}
    for item in remap:
        src, sep, dst = item.partition(':=')
        if not sep or not src or not dst:
            raise ValueError(f"bad remap {item!r}: expected FROM:=TO, e.g. /robot/odom:=odom")
        out[src] = dst
    return out


def replay_bag(bag, params=None, remap=None, topics=None, input_kind='auto',
               tracker_params_files=(), tracker_overrides=None, progress=False,
               on_message=None, keep=False, overlays=None):
    """Run the estimator over a bag in memory; return a :class:`ReplayResult`.

    :param params: estimator parameters (default: :func:`estimator_params`, the node's
        declared defaults).
    :param remap: ``{bag_topic: name}`` or a list of ``'FROM:=TO'``.
    :param topics: optional ``{role: name}`` overriding :data:`TOPICS` names (roles odom,
        normals, image, camera_info, truth).
    :param input_kind: 'normals', 'images', or 'auto' (normals if the bag has them).
    :param tracker_params_files: image mode: line_tracker parameter files, layered on the
        node's defaults (:func:`tracker_params`); ``tracker_overrides``: then e.g.
        ``{'n_lines': 2}``.
    :param on_message: optional callback ``f(count)`` after every message (tests).
    :param keep: also keep the accepted normals (``res.normals``, for a batch fit) and both
        cores' results of every message (``res.alt``, for ``--compare``).
    :param overlays: image mode: write an overlay PNG per image into this directory (sites by
        state, segments, ids, good-site ratios).
    :raises BagError, BagTopicError: unreadable bag, missing topics (the message lists the
        topics the bag has).
    """
    if params is None:
        params = estimator_params()
    names = {role: name for role, (name, _) in TOPICS.items()}
    names.update(topics or {})
    types = {role: t for role, (_, t) in TOPICS.items()}
    res = ReplayResult()
    node = NodeCore(params, both=keep)      # the other method only when compared
    res.method = node.core.method
    if keep:
        res.alt = {'observer': [], 'filter': []}

    def accepted(log_ns, out, cloud_in):
        res.est.append((log_ns, *out))
        if keep:
            t = out[1]
            res.normals.append((t, *msgs.cloud_to_normals(cloud_in)))
            for m, r in node.core.last.items():
                if r is not None:
                    res.alt[m].append((log_ns, None, t, r))
    with BagReader(bag, remap=_remap_arg(remap)) as rd:
        have = {n.lstrip('/'): t for n, t in rd.topics().items()}

        def present(role):
            return have.get(names[role].lstrip('/')) == types[role]
        if input_kind == 'auto':
            input_kind = ('images' if not present('normals') and present('image')
                          else 'normals')
        if input_kind not in ('normals', 'images'):
            raise ValueError(f"input must be 'auto', 'normals' or 'images', got {input_kind!r}")
        roles = ['odom'] + (['normals'] if input_kind == 'normals' else ['image', 'camera_info'])
        rd.require({names[r]: types[r] for r in roles})
        if present('truth'):
            roles.append('truth')
        res.input = input_kind
        counts = rd.message_counts()
        total = sum(counts.get(names[r], counts.get('/' + names[r].lstrip('/'), 0))
                    for r in roles)
        res.bag_duration = rd.duration_ns * 1e-9
        role_of = {names[r]: r for r in roles}
        res.counts = {r: 0 for r in roles}
        bar = outputs.Progress(total, progress)
        tracker = (TrackerCore(tracker_params(tracker_params_files, tracker_overrides),
                               overlays) if input_kind == 'images' else None)
        t_start = time.perf_counter()
        n = 0
        for topic, log_ns, msg in rd.messages([names[r] for r in roles]):
            role = role_of[topic]
            res.counts[role] += 1
            if role == 'odom':
                o = node.on_odom(msg)
                if o is not None:
                    res.odom.append((o[0], *o[1], *o[2]))
            elif role == 'normals':
                out = node.on_normals(msg)
                if out is not None:
                    accepted(log_ns, out, msg)
            elif role == 'truth':
                try:
                    ids, d, h, l = msgs.cloud_to_estimates(msg)   # noqa: E741
                    res.truth[msgs.stamp_to_sec(msg.header.stamp)] = (ids, d, l, h)
                except ValueError as exc:
                    res.reasons.setdefault('ground_truth', str(exc))
            elif role == 'camera_info':
                tracker.on_info(msg)
            else:
                cloud = tracker.on_image(msg)
                if cloud is not None:
                    res.lines.append((log_ns, cloud, tracker.segments))
                out = None if cloud is None else node.on_normals(cloud)
                if out is not None:
                    accepted(log_ns, out, cloud)
            n += 1
            bar.update(n)
            if on_message is not None:
                on_message(n)
        res.wall = time.perf_counter() - t_start
        bar.close(n)
    res.dropped = dict(node.dropped)
    res.time_resets = list(node.time_events)
    res.reasons.update(node.reasons)
    if tracker is not None:
        res.tracker = tracker.stats()
        res.dropped.update(tracker.dropped)
        res.reasons.update(tracker.reasons)
        if res.truth:
            _match_truth(res)
    return res


def tracker_params(params_files=(), overrides=None):
    """line_tracker node parameters, layered like :func:`estimator_params`.

    The schema's defaults (:data:`params.LINE_TRACKER`), each of ``params_files``
    (sections ``/**`` and ``line_tracker``), then ``overrides``; and the node's check that
    the ``endpoints`` are finite.
    """
    p = schema.resolve('line_tracker', _files(params_files), overrides)
    if not np.all(np.isfinite(np.asarray(p['endpoints'], float))):
        raise ValueError('line_tracker parameter endpoints must be finite numbers')
    return p


class TrackerCore:
    """The line_tracker node's image handling, without rclpy; rejected input is counted.

    Runs the same :class:`active_sfm_lines.ros.tracker_io.TrackerSession` as the node. Returns a
    ``lines/normals`` cloud with the image header per image (None when no line is tracked,
    as the node then publishes nothing).
    """

    def __init__(self, params, overlays=None):
        """Build from line_tracker parameters (:func:`tracker_params`); ``overlays``: a dir."""
        from ..vision.tracker import TrackerParams
        from ..ros.tracker_io import TrackerSession
        ends = params['endpoints']
        self.session = TrackerSession(
            TrackerParams(**{q.name: params[q.name] for q in schema.TRACKER_TUNING}),
            int(params['n_lines']),
            np.asarray(ends, float).reshape(-1, 2, 2) if ends else None,
            params['camera_frame'])
        self.frames = 0
        self.empty = 0
        self.init_frames = []
        self.time = 0.0
        self.dropped = {'images': 0, 'camera_info': 0}
        self.reasons = {}
        self.segments = None       # lines/segments cloud of the last image with lines
        self.overlays = overlays
        if overlays:
            os.makedirs(overlays, exist_ok=True)

    def on_info(self, msg):
        """Handle a camera_info."""
        try:
            self.session.set_camera_info(msg)
        except ValueError as exc:
            self.dropped['camera_info'] += 1
            self.reasons.setdefault('camera_info', str(exc))

    def on_image(self, msg):
        """Handle an image; return the lines/normals cloud (or None: nothing published)."""
        import cv2
        t0 = time.perf_counter()
        try:
            _, gray, out, events, cloud = self.session.process(msg)
        except (ValueError, cv2.error) as exc:
            self.dropped['images'] += 1
            self.reasons.setdefault('images', str(exc))
            return None
        finally:
            self.time += time.perf_counter() - t0
        if events['initialised']:
            self.init_frames.append(self.frames)
        self.segments = events['segments']
        if self.overlays:
            from ..vision.evaluate import overlay
            cv2.imwrite(os.path.join(self.overlays, f'overlay.{self.frames:06d}.png'),
                        overlay(gray, out, self.session.tracker))
        self.frames += 1
        self.empty += cloud is None
        return cloud

    @property
    def params(self):
        """The tracker.TrackerParams in use."""
        return self.session.params

    def stats(self):
        """Frames tracked, frames without a published cloud, (re)initialisation frames."""
        return {'frames': self.frames, 'frames_without_lines': self.empty,
                'init_frame': self.init_frames[0] if self.init_frames else None,
                'init_frames': self.init_frames, 'tracker_time_s': self.time}


def replay(bag, output, params_files=(), overwrite=False, remap=None, topics=None,
           input_kind='auto', tracker_params_files=(), tracker_overrides=None, figures=True,
           storage='mcap', progress=False, on_message=None, overrides=None, method=None,
           compare=False, loss='l2', loss_scale=3.0, overlays=None):
    """Replay ``bag`` and write the outputs into ``output``; return the summary dict.

    Parameters as the nodes get them: the schema's defaults, then each of ``params_files``
    (estimator) / ``tracker_params_files`` (line_tracker, image bags) in order, then
    ``overrides``: ``NAME:=VALUE`` strings for the estimator, ``line_tracker:NAME:=VALUE``
    for the tracker (``estimator:NAME:=VALUE`` also works), or {node: {name: value}}.

    ``method``: the estimates written ('observer' or 'filter' set the estimator parameter
    ``method``; 'batch' fits all of the bag's data at once, :func:`compare.batch_estimates`,
    with ``loss`` 'l2', 'huber' or 'cauchy' and ``loss_scale``); None: the parameter's
    value. ``compare``: also run all three and write ``compare.md``, ``compare.png`` and the
    summary's ``compare`` (one table per line, :func:`compare.compare`).

    Everything is written into a temporary sibling directory renamed to ``output`` at the
    end; on any exception (KeyboardInterrupt included) nothing is left behind.
    """
    from . import compare as cmp
    if method is not None and method not in REPLAY_METHODS:
        raise ValueError(f"method must be one of {', '.join(REPLAY_METHODS)}; got {method!r}")
    out = Path(os.path.abspath(os.fspath(output)))
    outputs.check_output(out, overwrite)
    if not isinstance(overrides, dict):
        overrides = schema.split_overrides(overrides, ('estimator', 'line_tracker'))
    est_over = dict(overrides.get('estimator') or {})
    if method in ('observer', 'filter'):
        est_over['method'] = method
    params = estimator_params(params_files, est_over)
    trk = dict(overrides.get('line_tracker') or {}, **(tracker_overrides or {}))
    # checked now, so that a bad tracker parameter fails before the bag is read
    tracker_params(tracker_params_files, trk)
    batch = method == 'batch' or compare
    res = replay_bag(bag, params, remap, topics, input_kind, tracker_params_files, trk,
                     progress, on_message, keep=batch, overlays=overlays)
    if not res.est:
        raise BagError(f'bag {bag}: no estimate was produced ({res.counts} messages read, '
                       f'dropped {res.dropped}: {res.reasons or "no reason recorded"})')
    write_extra, comparison = None, None
    if batch:
        t0 = time.perf_counter()
        b_est = cmp.batch_estimates(res, params, loss, loss_scale)
        t_batch = time.perf_counter() - t0
        if not b_est:
            raise BagError(f'bag {bag}: the batch fitted no line (each needs at least 10 '
                           'normals with odometry)')
    if compare:
        by_method = {'observer': res.series(res.alt['observer']),
                     'filter': res.series(res.alt['filter']), 'batch': res.series(b_est)}
        comparison = cmp.compare(by_method, bool(res.truth))
        comparison['table'] = cmp.format_compare(comparison)

        def extra(directory):
            (directory / 'compare.md').write_text(comparison['table'])
            names = ['compare.md']
            if figures:
                from ..figures import compare_figure
                compare_figure(by_method, str(directory / 'compare.png'), bool(res.truth))
                names.append('compare.png')
            return names
        write_extra = extra
    if method == 'batch':
        res.est, res.method = b_est, 'batch'
    series = res.series()
    summary = outputs.summarize(res, series)
    if batch:
        summary['batch'] = {'loss': loss, 'loss_scale': loss_scale, 'wall_time': t_batch}
    if comparison is not None:
        summary['compare'] = comparison
    summary['bag'] = os.path.abspath(os.fspath(bag))
    summary['params_files'] = [os.path.abspath(f) for f in _files(params_files)]
    summary['parameters'] = params
    summary['output'] = str(out)
    summary['table'] = outputs.write(out, overwrite, res, series, summary, storage, figures,
                                     write_extra)
    return summary

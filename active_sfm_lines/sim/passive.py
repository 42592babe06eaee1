"""Seeded passive-motion runs of the simulated world, as the message streams of a bag.

:func:`passive_run` drives :class:`world.SimWorld` with a scripted command (no active control)
exactly as :func:`bags.record.record_sim` does -- odometry and normals events at their rates,
sorted by stamp with odometry first at equal stamps, the world advanced to each event and the
command set after it, one Generator for all noise -- but returns the streams in memory instead
of writing a bag (no ROS needed): odometry (t, v_base, w_base), normals (t, ids, h) and the
ground truth (t, ids, d, l, h) at each normals stamp. With the same command, seed and lines
the normals and odometry equal those of a bag written by record_sim.

:data:`MOTIONS` are the passive bags of the line-filter acceptance: straight drive, arc,
rotation in place (camera mounted :data:`ROTATION_MOUNT` m ahead of the rotation axis, since a
camera on the axis does not translate and sees no parallax at all) and slow creep; three
lines 1.5 to 3 m ahead of the camera (:func:`acceptance_lines`).
"""

from dataclasses import dataclass, field

import numpy as np

from ..core.extrinsic import Extrinsic
from .world import SimWorld


def _straight(t):
    return np.array([0.05, 0.08, 0.0])


def _arc(t):
    return np.array([0.06, 0.0, 0.06])


def _rotation(t):
    return np.array([0.0, 0.0, 0.3 * np.sin(0.8 * t)])


def _creep(t):
    return np.array([0.02, 0.015, 0.0])


#: Passive commands (vx, vy, wz) of base_link, by name.
MOTIONS = {'straight': _straight, 'arc': _arc, 'rotation': _rotation, 'creep': _creep}
#: Camera x offset (m, base_link) of the rotation-in-place run.
ROTATION_MOUNT = 0.25


def acceptance_lines(extrinsic):
    """Three lines 1.5, 2.2 and 3 m ahead of the camera (vertical, horizontal, oblique).

    Returns (d, n) in odom (the initial base_link).
    """
    c = np.asarray(extrinsic.t, float)
    pts = c + np.array([[1.5, 0.3, 0.0], [2.2, 0.0, 0.6], [3.0, -0.4, -0.1]])
    dirs = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [0.3, 0.6, 0.74]])
    dirs /= np.linalg.norm(dirs, axis=-1, keepdims=True)
    return dirs, np.cross(pts, dirs)


@dataclass
class PassiveRun:
    """Streams of one run; ``odom`` arrays (M,), (M, 3), (M, 3); lists of messages."""

    extrinsic: Extrinsic
    odom_t: np.ndarray
    odom_v: np.ndarray
    odom_w: np.ndarray
    normals: list = field(default_factory=list)      # (t, ids, h)
    truth: list = field(default_factory=list)        # (t, ids, d, l, h)
    events: list = field(default_factory=list)       # ('odom', i) / ('normals', k) in order
    odom_pose: list = field(default_factory=list)    # (x, y, yaw) of base_link at odom i

    def feed(self, core):
        """Feed the streams in log order into ``core.add_odom`` / ``core.add_normals``.

        Returns the list of add_normals results.
        """
        out = []
        for kind, i in self.events:
            if kind == 'odom':
                core.add_odom(self.odom_t[i], self.odom_v[i], self.odom_w[i])
            else:
                out.append(core.add_normals(*self.normals[i]))
        return out


def passive_run(motion='straight', duration=12.0, seed=0, odom_noise=0.0, normal_noise=0.0,
                odom_rate=50.0, normals_rate=30.0, extrinsic=None, lines=None, lag=0.1):
    """Simulate a passive run; ``motion`` a name of :data:`MOTIONS` or a function t -> cmd.

    ``extrinsic`` defaults to the standard mount (for 'rotation': :data:`ROTATION_MOUNT` m
    ahead of the axis); ``lines`` (d, n) in odom default to :func:`acceptance_lines`.
    """
    command = MOTIONS[motion] if isinstance(motion, str) else motion
    if extrinsic is None:
        extrinsic = Extrinsic()
        if motion == 'rotation':
            extrinsic = Extrinsic(t=np.array([ROTATION_MOUNT, 0.0, 0.3]))
    world = SimWorld(extrinsic=extrinsic, n_lines=3, seed=seed, odom_noise=odom_noise,
                     normal_noise=normal_noise, lag=lag)
    d, n = acceptance_lines(extrinsic) if lines is None else lines
    world.d_w, world.n_w = np.asarray(d, float), np.asarray(n, float)
    world.ids = np.arange(len(world.d_w), dtype=np.uint32)
    events = []
    n_odom = int(np.floor(duration * odom_rate)) + 1
    n_norm = int(np.floor(duration * normals_rate)) + 1
    events += [(int(round(k * 1e9 / odom_rate)), 0) for k in range(n_odom)]
    events += [(int(round(k * 1e9 / normals_rate)), 1) for k in range(n_norm)]
    events.sort()
    ot, ov, ow = [], [], []
    run = PassiveRun(extrinsic, None, None, None)
    for rel_ns, kind in events:
        t = rel_ns * 1e-9
        world.advance(t)
        world.set_command(command(t))
        if kind == 0:
            v, w = world.odom_twist()
            run.events.append(('odom', len(ot)))
            run.odom_pose.append(world.pose())
            ot.append(t)
            ov.append(v)
            ow.append(w)
        else:
            ids_t, d_t, l_t, h_t = world.true_lines()
            ids, h = world.normals()
            run.events.append(('normals', len(run.normals)))
            run.normals.append((t, ids.astype(np.int64), h))
            run.truth.append((t, ids_t, d_t, l_t, h_t))
    run.odom_t, run.odom_v, run.odom_w = np.array(ot), np.array(ov), np.array(ow)
    return run

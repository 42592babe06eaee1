"""The closed loop of the estimator's and controller's cores on the simulated world, no DDS.

The nodes' wiring without ROS, deterministic: :class:`world.SimWorld` (its odometry and
normals noise), a :class:`methods.MethodEstimator` and a :class:`supervisor.Controller` built
from the keyword arguments the caller gives (the nodes' defaults come from the parameter schema,
which sits above this module: ``{q.name: schema.defaults('estimator')[q.name] for q in
schema.ESTIMATOR_CORE}``), normals at 30 Hz, odometry and control at 50 Hz (the
command 0.1 ms after each odometry sample); the controller uses the estimate the estimator
publishes (issue 11, item 4). Both cores of the estimator are fed, so the record holds the
error of each at every normals stamp, whichever ``method`` drives the controller.

The DDS version is test/test_nodes_closed_loop.py.
"""

from dataclasses import dataclass, field

import numpy as np

from ..core.geometry import line_error
from ..core.methods import MethodEstimator
from ..core.supervisor import Controller
from .world import SimWorld

NORMALS_RATE = 30.0
ODOM_RATE = 50.0


@dataclass
class LoopRecord:
    """One closed loop's streams; ``errors[m]`` is (T, N) for core m at the normals stamps."""

    t: np.ndarray = None                       # normals stamps (T,)
    method: str = 'observer'                   # the estimates published (the controller's)
    errors: dict = field(default_factory=dict)  # method -> (T, N) error of its estimate
    odom: list = field(default_factory=list)    # (t, v_base (3,), w_base (3,)) as measured
    normals: list = field(default_factory=list)  # (t, ids, h) as measured
    truth: list = field(default_factory=list)   # (ids, d, l, h) at each normals stamp
    world: SimWorld = None

    def error(self):
        """Error of the published estimate (the estimator's ``method``), (T, N)."""
        return self.errors[self.method]


def closed_loop(n_lines, seed, duration, estimator, controller, world=None):
    """Run the loop for ``duration`` s; return a :class:`LoopRecord`.

    ``estimator`` and ``controller``: the keyword arguments of :class:`MethodEstimator` and
    :class:`Controller`; ``world`` those of :class:`SimWorld` beyond ``n_lines`` and ``seed``.
    """
    w = SimWorld(n_lines=n_lines, seed=seed, **(world or {}))
    e = MethodEstimator(**estimator)
    c = Controller(**controller)
    n_odom = int(duration * ODOM_RATE) + 1
    n_norm = int(duration * NORMALS_RATE) + 1
    ev = sorted([(k / ODOM_RATE, 0) for k in range(n_odom)]
                + [(k / NORMALS_RATE, 1) for k in range(n_norm)]
                + [(k / ODOM_RATE + 1e-4, 2) for k in range(n_odom)])
    rec = LoopRecord(world=w, method=e.method)
    ts, errs = [], {'observer': [], 'filter': []}
    for t, kind in ev:
        w.advance(t)
        if kind == 0:
            v, om = w.odom_twist()
            rec.odom.append((t, v, om))
            e.add_odom(t, v, om)
            c.set_odom(t)
        elif kind == 1:
            truth = w.true_lines()
            _, d, l, h_true = truth
            ids, h = w.normals()
            r = e.add_normals(t, ids, h)
            c.set_normals(t, ids, h)
            c.set_estimates(t, t, r['ids'], r['chi'])
            rec.normals.append((t, ids, h))
            rec.truth.append(truth)
            ts.append(t)
            for m in ('observer', 'filter'):
                q = e.last[m]
                errs[m].append(line_error(d, l, h_true, q['d'], q['l'], q['h']))
        else:
            w.set_command(c.step(t)['u'])
    rec.t = np.array(ts)
    rec.errors = {m: np.array(x) for m, x in errs.items()}
    return rec

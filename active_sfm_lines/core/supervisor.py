"""ROS-free controller core: the planar active law with safety around it.

At each control period the ``controller`` node calls :meth:`Controller.step` with the current
time; the core returns the planar base command u = (vx, vy, wz) (base_link) and a state:

* ``waiting`` -- no (or stale) normals, estimates or odometry: zero. Inputs older than
  ``input_timeout`` (receive time) are stale; when they come back the motion restarts from
  rest. The lines are those of the ids with fresh normals *and* fresh estimates: normals
  and estimates are kept per id (the newest of each id, forgotten once stale), so a message
  whose ids have no estimate (e.g. a second publisher on lines/normals with ids of its own)
  neither starts nor stops a motion; it only counts once the estimator estimates those ids.
  A receive time ahead of ``now`` (the clock went back) is stale too.
* ``starting`` -- the law is singular at rest (J = 0 at nu = 0), so the base accelerates at
  ``accel_max`` along :meth:`control.ActiveLaw.informative_direction` up to ``start_speed``;
  then the law takes over with that velocity as its state.
* ``active`` -- :meth:`control.ActiveLaw.command` on the measured normals and the estimated chi
  of the ids present in both, with the law's ``variant``: ``bounded`` or ``paper``
  (eigenvalue regulation), ``passive`` (the start velocity kept) or ``information`` (the
  least-known line's information grows fastest; the core accumulates each id's information
  from the commands it sent, docs/information_law.md); (vx, vy) follow the law's own
  velocity state, bounded by the law
  (|(vx, vy)| <= ``speed_max``, |d(vx, vy)/dt| <= ``accel_max``); wz is the law's hold term,
  bounded by ``wz_max`` and rate-limited by ``wz_accel_max``.
* ``converged`` (if ``stop_on_convergence``: every line's estimate is steady, see
  :class:`estimator.ConvergenceMonitor`), ``done`` (after ``max_duration`` of motion: the
  time spent starting or active, summed over the motions; waiting does not count): zero,
  latched until :meth:`Controller.restart` (or, for ``done``, a larger ``max_duration``).

Stops (waiting, converged, done, shutdown) are immediate zeros, not ramps: the acceleration
limit applies to every non-zero command.
"""

import numpy as np

from .extrinsic import Extrinsic
from .law import ActiveLaw, LineInformation, Planar
from .estimator import ConvergenceMonitor
from .geometry import check_finite

STATES = ('waiting', 'starting', 'active', 'converged', 'done')


class Controller:
    """Eigenvalue regulation on an omnidirectional base with limits and timeouts."""

    def __init__(self, extrinsic=None, k1=1.0, k2=1.0, sigma_des=(0.3, 0.6),
                 variant='bounded', speed_max=0.5, accel_max=1.0, wz_max=0.5,
                 wz_accel_max=2.0, start_speed=0.2, input_timeout=0.25, max_duration=60.0,
                 stop_on_convergence=False, convergence_rate=0.05):
        """Create the controller; parameters as in the module docstring.

        The defaults are the controller node's tuned ones: :mod:`active_sfm_lines.params`
        reads them from this signature (the paper's simulation gains are in SimConfig).
        """
        self.extrinsic = extrinsic if extrinsic is not None else Extrinsic()
        self.law = ActiveLaw(Planar(self.extrinsic), k1, k2, sigma_des, variant,
                             nu_max=speed_max, nu_dot_max=accel_max)
        self.monitor = ConvergenceMonitor(convergence_rate)
        self.wz_max = self.wz_accel_max = self.start_speed = None
        self.input_timeout = self.max_duration = None
        self.set_params(wz_max=wz_max, wz_accel_max=wz_accel_max, start_speed=start_speed,
                        input_timeout=input_timeout, max_duration=max_duration)
        self.stop_on_convergence = bool(stop_on_convergence)
        self.normals = {}                        # id -> (t_receive, h (3,))
        self.estimates = {}                      # id -> (t_receive, chi (3,))
        self.t_odom = None
        self.state = 'waiting'
        self.u = np.zeros(3)
        self.t_prev = None
        self.motion_time = 0.0                   # time spent starting or active (s)
        self.converged = {}
        self.u_lin_dot = None
        self.direction = None
        self.info = {}                           # id -> (information Y (3, 3), last seen)

    # -- parameters -----------------------------------------------------------------------
    def set_params(self, **kw):
        """Change parameters at run time; ValueError (and no change) if any is out of range.

        Law gains (k1, k2, sigma_des, variant) and the limits speed_max, accel_max (the law's
        nu_max, nu_dot_max), wz_max, wz_accel_max, start_speed, input_timeout, max_duration.
        """
        law_kw = {}
        for a, b in (('speed_max', 'nu_max'), ('accel_max', 'nu_dot_max')):
            if a in kw:
                law_kw[b] = kw.pop(a)
        for g in ('k1', 'k2', 'sigma_des', 'variant'):
            if g in kw:
                law_kw[g] = kw.pop(g)
        for name, v in kw.items():
            if name not in ('wz_max', 'wz_accel_max', 'start_speed', 'input_timeout',
                            'max_duration', 'stop_on_convergence'):
                raise ValueError(f'unknown controller parameter {name!r}')
            if name != 'stop_on_convergence' and not (np.isfinite(v) and v > 0):
                raise ValueError(f'{name} must be finite and > 0, got {v}')
        for name in ('nu_max', 'nu_dot_max'):
            if name in law_kw and not np.isfinite(law_kw[name]):
                raise ValueError(f'{name} must be finite, got {law_kw[name]}')
        start = kw.get('start_speed', self.start_speed)
        vmax = law_kw.get('nu_max', getattr(self.law, 'nu_max', np.inf))
        if start is not None and start > vmax:
            raise ValueError(f'start_speed {start} exceeds speed_max {vmax}')
        if law_kw:
            self.law.set_gains(**law_kw)
        for name, v in kw.items():
            setattr(self, name, bool(v) if name == 'stop_on_convergence' else float(v))
        if getattr(self, 'state', None) == 'done' and self.motion_time < self.max_duration:
            self.state = 'waiting'           # a larger max_duration lets the motion go on

    def restart(self):
        """Leave a final state (done, converged): waiting, motion time and convergence reset.

        Returns the state that was left. The next step with fresh inputs starts from rest.
        """
        left = self.state
        self.stop('waiting')
        self.motion_time = 0.0
        self.monitor.tracks.clear()
        self.converged = {}
        return left

    @property
    def speed_max(self):
        """Bound on |(vx, vy)| (m/s)."""
        return self.law.nu_max

    @property
    def accel_max(self):
        """Bound on |d(vx, vy)/dt| (m/s^2)."""
        return self.law.nu_dot_max

    # -- inputs ---------------------------------------------------------------------------
    def set_normals(self, now, ids, h):
        """Measured normals (ids (N,), unit h (N, 3)) received at time ``now``."""
        h = check_finite('normals', h).reshape(-1, 3)
        ids = np.asarray(ids).reshape(-1).astype(np.int64)
        if len(ids) != len(h):
            raise ValueError(f'{len(ids)} ids but {len(h)} normals')
        now = float(now)
        self.normals.update((i, (now, x)) for i, x in zip(ids.tolist(), h))

    def set_estimates(self, now, stamp, ids, chi):
        """Chi estimates (N, 3) of ``ids``, received at ``now``, of stamp ``stamp``."""
        chi = check_finite('chi estimates', chi).reshape(-1, 3)
        ids = np.asarray(ids).reshape(-1).astype(np.int64)
        if len(ids) != len(chi):
            raise ValueError(f'{len(ids)} ids but {len(chi)} estimates')
        now = float(now)
        self.estimates.update((i, (now, x)) for i, x in zip(ids.tolist(), chi))
        conv = self.monitor.update(float(stamp), ids, chi)
        self.converged.update(zip(ids.tolist(), conv.tolist()))

    def set_odom(self, now):
        """Odometry received at ``now`` (the law uses its own velocity state, see the docs)."""
        self.t_odom = float(now)

    def _fresh(self, now, t):
        """Return True if an input received at ``t`` is fresh at ``now`` (not old, not ahead)."""
        return t is not None and -self.input_timeout <= now - t <= self.input_timeout

    def _forget_stale(self, now):
        for by_id in (self.normals, self.estimates):
            for i in [i for i, (t, _) in by_id.items() if not self._fresh(now, t)]:
                del by_id[i]
        for i in [i for i in self.converged if i not in self.estimates]:
            del self.converged[i]

    def stale(self, now):
        """Names of the inputs that are missing or older than input_timeout."""
        out = []
        for name, by_id in (('normals', self.normals), ('estimates', self.estimates)):
            if not any(self._fresh(now, t) for t, _ in by_id.values()):
                out.append(name)
        if not self._fresh(now, self.t_odom):
            out.append('odom')
        return out

    # -- control --------------------------------------------------------------------------
    def _lines(self):
        """Return h and chi of the ids with (fresh) normals and estimates, by id."""
        ids = sorted(set(self.normals) & set(self.estimates))
        if not ids:
            return None, None, []
        return (np.array([self.normals[i][1] for i in ids]),
                np.array([self.estimates[i][1] for i in ids]), np.array(ids, np.int64))

    def _information(self, now, ids, h, chi, dt):
        """Information levels of the lines (the ``information`` variant; else None).

        Each id's information matrix (:class:`law.LineInformation`) is carried over the last
        period with the command that was applied during it (self.u, through the extrinsic)
        and this step's normals and estimates; ids unseen for 1 s are forgotten.
        """
        if self.law.variant != 'information':
            self.info = {}
            return None
        ids = [int(i) for i in ids]
        acc = LineInformation((len(ids),))
        acc.Y = np.array([self.info.get(i, (np.zeros((3, 3)), now))[0] for i in ids])
        if dt > 0:
            law = self.law
            nu = law.P @ self.u[:2] + law.Q @ self.u[2:]
            om = law.S @ self.u[2:]
            acc.update(h, chi, nu, om, dt)
        self.info = {i: v for i, v in self.info.items() if now - v[1] <= 1.0}
        self.info.update({i: (Y, now) for i, Y in zip(ids, acc.Y)})
        return acc.smallest(h)

    def stop(self, state='waiting'):
        """Zero the command and enter ``state`` (a later step restarts from rest if waiting)."""
        self.state = state
        self.u = np.zeros(3)
        return self.u.copy()

    def step(self, now):
        """Return the command (vx, vy, wz) at time ``now`` and update the state.

        Returns a dict with ``u``, ``state``, ``reason`` and, while active, ``sigma2``.
        """
        now = float(now)
        dt = 0.0 if self.t_prev is None else max(0.0, now - self.t_prev)
        self.t_prev = now
        if self.state in ('starting', 'active'):
            self.motion_time += dt              # the last period was spent moving
        if self.state in ('converged', 'done'):
            return {'u': self.stop(self.state), 'state': self.state, 'reason': 'final'}
        if self.motion_time > self.max_duration:
            return {'u': self.stop('done'), 'state': 'done',
                    'reason': f'max_duration: {self.motion_time:.2f} s of motion'}
        self._forget_stale(now)
        stale = self.stale(now)
        if stale:
            return {'u': self.stop('waiting'), 'state': 'waiting',
                    'reason': 'stale: ' + ', '.join(stale)}
        h, chi, ids = self._lines()
        if h is None:
            return {'u': self.stop('waiting'), 'state': 'waiting',
                    'reason': 'no line in both normals and estimates'}
        if (self.stop_on_convergence and self.state == 'active'
                and all(self.converged.get(int(i), False) for i in ids)):
            return {'u': self.stop('converged'), 'state': 'converged', 'reason': 'converged'}
        if self.state == 'waiting':
            self.state = 'starting'
            self.direction = self.law.informative_direction(h)
        if self.state == 'starting':
            self._information(now, ids, h, chi, dt)
            speed = min(self.start_speed, np.linalg.norm(self.u[:2]) + self.accel_max * dt)
            self.u = np.array([*(speed * self.direction), 0.0])
            if speed >= self.start_speed - 1e-12:
                self.law.reset(self.u[:2])
                self.u_lin_dot = None
                self.state = 'active'
            return {'u': self.u.copy(), 'state': 'starting', 'reason': ''}
        if dt > 0 and self.u_lin_dot is not None:
            # integrate the law's velocity state over the period that actually elapsed
            self.law.advance(self.u_lin_dot, dt)
        level = self._information(now, ids, h, chi, dt)
        cmd = self.law.command(h, chi, info=level)
        self.u_lin_dot = np.asarray(cmd['u_lin_dot'], float)
        u = np.asarray(cmd['u'], float)
        if not np.all(np.isfinite(u)):
            raise ValueError('control law produced a non-finite command')
        wz = float(np.clip(u[2], -self.wz_max, self.wz_max))
        dw = self.wz_accel_max * dt
        wz = float(np.clip(wz, self.u[2] - dw, self.u[2] + dw))
        self.u = np.array([u[0], u[1], wz])
        return {'u': self.u.copy(), 'state': 'active', 'reason': '', 'sigma2': cmd['sigma2']}

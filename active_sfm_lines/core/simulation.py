"""Closed-loop simulation of active structure-from-motion for lines (Sec. IV-A).

Ground truth is an exact rigid-body simulation: the camera pose is integrated on SE(3) with the
commanded twist held over each step (T <- T exp(xi dt)) and the static world lines are
transformed exactly into the camera frame at every step, so the model of
:mod:`.dynamics` is never used to produce the truth.

The simulation is vectorised over independent runs (R) and lines per run (N): the Monte Carlo
runs all its lines as one batch.
"""

from dataclasses import dataclass, field

import numpy as np

from . import dynamics as dyn
from .extrinsic import Extrinsic
from .law import ActiveLaw, best_reachable, LineInformation, Planar, SixDof
from .geometry import binormalized_from_euclidean, line_error, se3_exp, transform_line
from .metrics import convergence_time
from .estimator import GAIN_SCHEDULES, gain_schedule
from .observer import LineObserver


@dataclass
class SimConfig:
    """Parameters of a simulation run (defaults: the paper's Sec. IV-A)."""

    duration: float = 10.0
    dt: float = 0.005            # control / measurement period (s)
    alpha: float = 2000.0
    alpha_final: float = 0.0     # gain schedule as the estimator node's (0: constant alpha)
    alpha_info: float = 0.3      # 'exponential': excitation over which alpha decays by 1/e
    gain_schedule: str = 'exponential'   # or 'information' (the node's default)
    alpha_kappa: float = 10.0    # 'information': the gain falls like alpha_kappa / I
    k1: float = 1.0
    k2: float = 1.0
    sigma_des: tuple = (0.1, 0.2)
    variant: str = 'bounded'
    nu_max: float = 1.0          # bounded variant only (m/s)
    nu_dot_max: float = 5.0      # bounded variant only (m/s^2)
    base: str = '6dof'           # '6dof' or 'planar'
    nu0: float = 0.3             # initial speed (m/s), random direction
    noise_h: float = 0.0         # angular noise on h (rad, std)
    noise_twist: float = 0.0     # relative noise on each measured twist component (std)
    max_substep: float = 0.005
    hysteresis: float = 0.1
    start_delay: float = 0.0     # robot starts moving after this time (s)
    nu_abort: float = 10.0       # a run whose |nu| exceeds this (m/s) has diverged: halted
    estimator: str = 'observer'  # 'observer' (eq. obs_z, the paper's) or 'filter' (LineFilter)
    extrinsic: Extrinsic = field(default_factory=Extrinsic)

    def law(self):
        """Build the control law for this configuration."""
        act = SixDof() if self.base == '6dof' else Planar(self.extrinsic)
        if self.base not in ('6dof', 'planar'):
            raise ValueError(f"base must be '6dof' or 'planar', got {self.base!r}")
        paper = self.variant == 'paper'
        return ActiveLaw(act, self.k1, self.k2, self.sigma_des, self.variant,
                         nu_max=np.inf if paper else self.nu_max,
                         nu_dot_max=np.inf if paper else self.nu_dot_max)


def random_lines(rng, shape, cube=3.0, z_near=0.5, min_depth=0.2):
    """World lines through a random point of a cube of side ``cube`` in front of the camera.

    The camera starts at the world origin with the world axes (optical frame). The point is
    uniform in [-cube/2, cube/2]^2 x [z_near, z_near + cube], the direction uniform on the
    sphere; lines closer than ``min_depth`` to the camera are drawn again. Returns (d, n).
    """
    shape = tuple(np.atleast_1d(shape))
    d = np.zeros(shape + (3,))
    n = np.zeros(shape + (3,))
    todo = np.ones(shape, bool)
    while todo.any():
        m = int(todo.sum())
        p = rng.uniform([-cube / 2, -cube / 2, z_near], [cube / 2, cube / 2, z_near + cube],
                        (m, 3))
        u = rng.normal(size=(m, 3))
        u /= np.linalg.norm(u, axis=-1, keepdims=True)
        d[todo], n[todo] = u, np.cross(p, u)        # eq. (depth_moment)
        todo = np.linalg.norm(n, axis=-1) < min_depth
    return d, n


def random_chi_guess(rng, h, depth_range=(0.5, 3.0)):
    """Random initial chi_hat: a random direction orthogonal to h over a random depth."""
    g = rng.normal(size=h.shape)
    g -= h * np.sum(g * h, -1, keepdims=True)
    g /= np.linalg.norm(g, axis=-1, keepdims=True)
    return g / rng.uniform(*depth_range, size=h.shape[:-1])[..., None]


def board_lines(distance=1.5, camera_height=0.3):
    """Three lines about ``distance`` ahead of the base, like the paper's board (base_link).

    A vertical line, a horizontal one above the camera and a diagonal one, as (d, n) in
    base_link (x forward, y left, z up).
    """
    pts = np.array([[distance, 0.35, camera_height],
                    [distance + 0.1, 0.0, camera_height + 0.45],
                    [distance - 0.1, -0.3, camera_height - 0.15]])
    dirs = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [0.0, np.sqrt(0.5), np.sqrt(0.5)]])
    return dirs, np.cross(pts, dirs)


def perturb_normals(rng, h, sigma):
    """Angular noise: rotate each h by a random tangent vector of std ``sigma`` (rad)."""
    if sigma <= 0:
        return h
    g = rng.normal(scale=sigma, size=h.shape)
    g -= h * np.sum(g * h, -1, keepdims=True)
    x = h + g
    return x / np.linalg.norm(x, axis=-1, keepdims=True)


@dataclass
class SimResult:
    """Time series of a run; arrays are (T, R, N, ...) or (T, R, ...)."""

    t: np.ndarray
    error: np.ndarray            # (T, R, N)
    true: dict                   # d, l, h, chi_ab: (T, R, N, .)
    est: dict                    # d, l, h, chi_ab
    sigma2: np.ndarray           # (T, R, 2) mean eigenvalues
    nu: np.ndarray               # (T, R, 3) paper convention
    omega: np.ndarray            # (T, R, 3)
    u: np.ndarray                # (T, R, n_lin + n_ang) actuation
    cam_pos: np.ndarray          # (T, R, 3) camera position in the world
    k: np.ndarray                # (T, R, N) eliminated coordinate
    best_sigma2: np.ndarray      # (R, 2) best reachable eigenvalues at the end
    info: np.ndarray = None      # (T, R, N) smallest eigenvalue of each line's information
    stopped: tuple = None        # (time, reason) if the batch stopped before its duration
    diverged_at: np.ndarray = None   # (R,) time a run's |nu| passed nu_abort, NaN if never

    def convergence_time(self, threshold=0.01):
        """Convergence time per (run, line), NaN where not converged."""
        return convergence_time(self.t, self.error, threshold)


class _ObserverRuns:
    """The paper's observer (eq. obs_z) for all lines of all runs, one numpy bank.

    With ``cfg.alpha_final`` > 0 the gain follows the estimator node's schedule
    (:func:`estimator.gain_schedule`, ``cfg.gain_schedule``) of I, the excitation
    int sigma_1^2 dt (measured twist): 'exponential' with one gain per run, its least
    excited line's (as the node had it); 'information' with one gain per line (as the node
    has it now).
    """

    def __init__(self, cfg, R, N):
        if not (cfg.alpha_final >= 0 and cfg.alpha_info > 0 and cfg.alpha_kappa > 0):
            raise ValueError('alpha_final must be >= 0, alpha_info and alpha_kappa > 0')
        if cfg.gain_schedule not in GAIN_SCHEDULES:
            raise ValueError(f"gain_schedule must be one of {', '.join(GAIN_SCHEDULES)}")
        self.cfg, self.R, self.N = cfg, R, N
        self.obs = LineObserver(cfg.alpha, cfg.max_substep, cfg.hysteresis)
        self.excitation = np.zeros((R, N))

    def start(self, h, chi0):
        self.obs.reset(h.reshape(-1, 3), chi0.reshape(-1, 3))

    def _alpha(self):
        c = self.cfg
        if not c.alpha_final:
            return None
        a = gain_schedule(self.excitation, c.alpha, c.alpha_final, c.gain_schedule,
                          c.alpha_info, c.alpha_kappa)
        if c.gain_schedule == 'information':
            return a.reshape(-1)
        return np.repeat(a.max(-1), self.N)

    def update(self, h0, h1, tw, t):
        nu, om = dyn.paper_twist(*tw)
        tw = (np.repeat(nu, self.N, axis=0), np.repeat(om, self.N, axis=0))
        self.obs.update(h0.reshape(-1, 3), h1.reshape(-1, 3), tw, tw, self.cfg.dt,
                        alpha=self._alpha())
        self.excitation += np.sum(nu[:, None] * h1, -1) ** 2 * self.cfg.dt

    def estimate(self):
        R, N = self.R, self.N
        de, le, he = (x.reshape((R, N) + x.shape[1:]) for x in self.obs.estimate())
        return (de, le, he, self.obs.k.reshape(R, N), self.obs.chi().reshape(R, N, 3),
                self.obs.chi_ab.reshape(R, N, 2))


class _FilterRuns:
    """One :class:`line_filter.LineFilter` per run (the EKF, information accumulated).

    Its noise model is the simulation's: noise_h on h, noise_twist on each twist component
    (6 dof: the camera is the filter's base, identity extrinsic; planar: the extrinsic maps
    the base twist to the camera's by a signed permutation, so per-component relative noise
    is the same in both frames). The twist of a step is held over it: it is given as two
    odometry samples (just after the step's start and at its end), and the filter's
    noise_twist is sqrt(2) times the simulation's because it takes the two samples as
    independent draws (half the variance of one held draw). The filter starts from its own
    prior (initial_depth 1 m), not from chi0.
    """

    def __init__(self, cfg, R, N):
        from .line_filter import LineFilter
        self.cfg, self.R, self.N = cfg, R, N
        self.ext = (Extrinsic(np.eye(3), np.zeros(3)) if cfg.base == '6dof' else cfg.extrinsic)
        nh = cfg.noise_h if cfg.noise_h > 0 else 1e-5
        self.filters = [LineFilter(self.ext, noise_h=nh, noise_twist=np.sqrt(2) * cfg.noise_twist,
                                   max_gap=10 * cfg.dt, odom_hold=0.0)
                        for _ in range(R)]
        self.ids = np.arange(N)
        self.t = 0.0

    def start(self, h, chi0):
        eps = 1e-6 * self.cfg.dt
        for f, hr in zip(self.filters, h):
            f.add_odom(-eps, np.zeros(3), np.zeros(3))
            f.add_odom(0.0, np.zeros(3), np.zeros(3))
        self._outs = [f.add_normals(0.0, self.ids, hr) for f, hr in zip(self.filters, h)]

    def update(self, h0, h1, tw, t):
        v_c, w_c = tw
        R, T = self.ext.R, self.ext.t
        w_b = w_c @ R.T
        v_b = v_c @ R.T - np.cross(w_b, T)
        t0 = t - self.cfg.dt
        eps = 1e-6 * self.cfg.dt
        outs = []
        for f, vb, wb, hr in zip(self.filters, v_b, w_b, h1):
            f.add_odom(t0 + eps, vb, wb)
            f.add_odom(t, vb, wb)
            outs.append(f.add_normals(t, self.ids, hr))
        self._outs = outs

    def estimate(self):
        o = self._outs
        d, l, h, chi = (np.array([x[key] for x in o]) for key in ('d', 'l', 'h', 'chi'))
        k = dyn.eliminated_index(h)
        return d, l, h, k, chi, dyn.reduce_chi(chi, k)


def simulate(cfg, d_w, n_w, chi0, pose0=None, u0=None, rng=None):
    """Run the closed loop for R runs of N lines.

    d_w, n_w: world lines (R, N, 3); chi0: initial chi guesses in the initial camera frame
    (R, N, 3); pose0: (R_wc (R,3,3), t_wc (R,3)) camera poses in the world (identity by
    default); u0: initial velocity state (R, n_lin) (default: random direction, speed nu0).
    """
    rng = np.random.default_rng() if rng is None else rng
    d_w = np.asarray(d_w, float)
    n_w = np.asarray(n_w, float)
    R_runs, N = d_w.shape[:2]
    law = cfg.law()
    n_lin = law.actuation.n_lin
    if pose0 is None:
        Rwc, twc = np.tile(np.eye(3), (R_runs, 1, 1)), np.zeros((R_runs, 3))
    else:
        Rwc, twc = (np.array(x, float) for x in pose0)
    if u0 is None:
        u0 = rng.normal(size=(R_runs, n_lin))
        u0 *= cfg.nu0 / np.linalg.norm(u0, axis=-1, keepdims=True)
    law.reset(u0)
    info = LineInformation((R_runs, N))
    if cfg.estimator == 'observer':
        est = _ObserverRuns(cfg, R_runs, N)
    elif cfg.estimator == 'filter':
        est = _FilterRuns(cfg, R_runs, N)
    else:
        raise ValueError(f"estimator must be 'observer' or 'filter', got {cfg.estimator!r}")
    steps = int(round(cfg.duration / cfg.dt))
    rec = {k: [] for k in ('error', 'sigma2', 'nu', 'omega', 'u', 'pos', 'k', 'info')}
    tr = {k: [] for k in ('d', 'l', 'h', 'chi_ab')}
    es = {k: [] for k in ('d', 'l', 'h', 'chi_ab')}
    h_prev = tw_prev = None
    stopped = None
    diverged_at = np.full(R_runs, np.nan)
    for i in range(steps + 1):
        try:
            d, n = transform_line(Rwc[:, None], twc[:, None], d_w, n_w)
            d, l, h = binormalized_from_euclidean(d, n)
            h_meas = perturb_normals(rng, h, cfg.noise_h)
            if i == 0:
                est.start(h_meas, np.asarray(chi0, float))
            else:
                est.update(h_prev, h_meas, tw_prev, i * cfg.dt)
            de, le, he, k, chi_hat, chi_ab = est.estimate()
            level = info.smallest(h_meas)
            cmd = law.command(h_meas, chi_hat, k, info=level)
            # a run whose velocity diverged (the paper variant's exponential growth) is halted
            # where it is and counted; the other runs of the batch go on
            newly = (np.linalg.norm(cmd['nu'], axis=-1) > cfg.nu_abort) & np.isnan(diverged_at)
            diverged_at[newly] = i * cfg.dt
            halt = ~np.isnan(diverged_at)
            if np.any(halt):
                law.u_lin[halt] = 0.0
                for key in ('nu', 'omega', 'u', 'u_lin_dot'):
                    cmd[key][halt] = 0.0
        except ValueError as exc:
            # the closed loop left the model's domain (e.g. the paper variant's exponential
            # velocity growth): keep what was simulated so far and say why it stopped
            stopped = (i * cfg.dt, str(exc))
            break
        if i * cfg.dt < cfg.start_delay:
            cmd['u_lin_dot'] = np.zeros_like(cmd['u_lin_dot'])
            cmd['nu'], cmd['omega'] = np.zeros((R_runs, 3)), np.zeros((R_runs, 3))
            cmd['u'] = np.zeros_like(cmd['u'])
        rec['error'].append(line_error(d, l, h, de, le, he))
        rec['sigma2'].append(cmd['sigma2'])
        rec['nu'].append(cmd['nu'])
        rec['omega'].append(cmd['omega'])
        rec['u'].append(cmd['u'])
        rec['pos'].append(twc.copy())
        rec['k'].append(k.copy())
        rec['info'].append(level)
        for store, vals in ((tr, (d, l, h, dyn.reduce_chi(dyn.chi_from_line(d, l), k))),
                            (es, (de, le, he, chi_ab))):
            for key, v in zip(('d', 'l', 'h', 'chi_ab'), vals):
                store[key].append(v)
        if i == steps:
            break
        # true camera twist over the next step (held), and what odometry reports of it
        v_c, w_c = dyn.paper_twist(cmd['nu'], cmd['omega'])
        meas = [x * (1 + cfg.noise_twist * rng.normal(size=x.shape)) if cfg.noise_twist > 0
                else x for x in (v_c, w_c)]
        tw_prev = meas
        dR, dt_ = se3_exp(v_c * cfg.dt, w_c * cfg.dt)
        twc = twc + np.einsum('rij,rj->ri', Rwc, dt_)
        Rwc = Rwc @ dR
        h_prev = h_meas
        info.update(h_meas, chi_hat, cmd['nu'], cmd['omega'], cfg.dt)
        if i * cfg.dt >= cfg.start_delay:
            law.advance(cmd['u_lin_dot'], cfg.dt)
    # best reachable eigenvalues are defined for one line (rank-1 J); NaN otherwise
    best = np.full((R_runs, 2), np.nan)
    if N == 1 and tr['h']:
        hk = np.take_along_axis(tr['h'][-1], rec['k'][-1][..., None], -1)[:, 0, 0]
        best = best_reachable(cfg.sigma_des, hk)
    return SimResult(
        t=np.arange(len(rec['error'])) * cfg.dt, stopped=stopped, diverged_at=diverged_at,
        error=np.array(rec['error']),
        true={k: np.array(v) for k, v in tr.items()}, est={k: np.array(v) for k, v in es.items()},
        sigma2=np.array(rec['sigma2']), nu=np.array(rec['nu']), omega=np.array(rec['omega']),
        u=np.array(rec['u']), cam_pos=np.array(rec['pos']), k=np.array(rec['k']),
        info=np.array(rec['info']), best_sigma2=best)


def paper_scenario(cfg, runs=1, n_lines=1, seed=0):
    """Random lines and initial guesses as in Sec. IV-A, then :func:`simulate`."""
    rng = np.random.default_rng(seed)
    d_w, n_w = random_lines(rng, (runs, n_lines))
    _, _, h = binormalized_from_euclidean(d_w, n_w)
    chi0 = random_chi_guess(rng, h)
    return simulate(cfg, d_w, n_w, chi0, rng=rng)


def planar_scenario(cfg, distance=1.5, n_lines=3, seed=0, runs=1):
    """Omnidirectional base in front of the board lines (world = initial base_link)."""
    rng = np.random.default_rng(seed)
    d_b, n_b = board_lines(distance, cfg.extrinsic.t[2])
    d_b, n_b = d_b[:n_lines], n_b[:n_lines]
    ext = cfg.extrinsic
    d_w = np.broadcast_to(d_b, (runs,) + d_b.shape)
    n_w = np.broadcast_to(n_b, (runs,) + n_b.shape)
    d_c, n_c = transform_line(ext.R, ext.t, d_w, n_w)
    _, _, h = binormalized_from_euclidean(d_c, n_c)
    chi0 = random_chi_guess(rng, h)
    pose0 = (np.tile(ext.R, (runs, 1, 1)), np.tile(ext.t, (runs, 1)))
    # start along the most informative direction at speed nu0 (the law is singular at rest)
    u0 = cfg.nu0 * np.array([cfg.law().informative_direction(x) for x in h])
    return simulate(cfg, d_w, n_w, chi0, pose0=pose0, u0=u0, rng=rng)

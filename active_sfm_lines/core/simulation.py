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
from .law import ActiveLaw, best_reachable, Planar, SixDof
from .geometry import binormalized_from_euclidean, line_error, se3_exp, transform_line
from .metrics import convergence_time
from .observer import LineObserver


@dataclass
class SimConfig:
    """Parameters of a simulation run (defaults: the paper's Sec. IV-A)."""

    duration: float = 10.0
    dt: float = 0.005            # control / measurement period (s)
    alpha: float = 2000.0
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
    stopped: tuple = None        # (time, reason) if the batch stopped before its duration
    diverged_at: np.ndarray = None   # (R,) time a run's |nu| passed nu_abort, NaN if never

    def convergence_time(self, threshold=0.01):
        """Convergence time per (run, line), NaN where not converged."""
        return convergence_time(self.t, self.error, threshold)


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
    obs = LineObserver(cfg.alpha, cfg.max_substep, cfg.hysteresis)
    steps = int(round(cfg.duration / cfg.dt))
    rec = {k: [] for k in ('error', 'sigma2', 'nu', 'omega', 'u', 'pos', 'k')}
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
                obs.reset(h_meas.reshape(-1, 3), np.asarray(chi0, float).reshape(-1, 3))
            else:
                obs.update(h_prev.reshape(-1, 3), h_meas.reshape(-1, 3), tw_prev, tw_prev,
                           cfg.dt)
            de, le, he = (x.reshape((R_runs, N) + x.shape[1:]) for x in obs.estimate())
            k = obs.k.reshape(R_runs, N)
            cmd = law.command(h_meas, obs.chi().reshape(R_runs, N, 3), k)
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
        for store, vals in ((tr, (d, l, h, dyn.reduce_chi(dyn.chi_from_line(d, l), k))),
                            (es, (de, le, he, obs.chi_ab.reshape(R_runs, N, 2)))):
            for key, v in zip(('d', 'l', 'h', 'chi_ab'), vals):
                store[key].append(v)
        if i == steps:
            break
        # true camera twist over the next step (held), and what odometry reports of it
        v_c, w_c = dyn.paper_twist(cmd['nu'], cmd['omega'])
        meas = [x * (1 + cfg.noise_twist * rng.normal(size=x.shape)) if cfg.noise_twist > 0
                else x for x in (v_c, w_c)]
        nu_m, om_m = dyn.paper_twist(*meas)
        tw_prev = (np.repeat(nu_m, N, axis=0), np.repeat(om_m, N, axis=0))
        dR, dt_ = se3_exp(v_c * cfg.dt, w_c * cfg.dt)
        twc = twc + np.einsum('rij,rj->ri', Rwc, dt_)
        Rwc = Rwc @ dR
        h_prev = h_meas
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
        best_sigma2=best)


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

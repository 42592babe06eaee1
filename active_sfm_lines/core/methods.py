"""The estimator node's core: the paper's observer and the line filter side by side.

:class:`MethodEstimator` feeds every odometry and normals message to both
:class:`estimator.Estimator` (the paper's observer, eq. obs_z) and
:class:`line_filter.LineFilter` (the EKF of all lines, issue 11), and returns the result of the
one ``method`` names. Both are always warm, so switching ``method`` at run time (like
``alpha``) hands over to an estimator that has seen the same data: the next estimate comes
from the other core, with no transient. The price is running both (bench/bench_filter.py:
the joint filter about 45 us per line per normals message on an idle VM, 1.08 times the
former one-EKF-per-line filter; the observer about 50 us).

The result has the layout both cores share (``ids``, ``d``, ``l``, ``h``, ``chi``,
``innovation``, ``sigma2``, ``new``, ``reset``, ``converged``, ``failed``) plus, whatever the
method, the filter's uncertainty of each line: ``std_max`` (largest standard deviation of
the chart coordinates), ``info_eig`` (eigenvalues of the information matrix, ascending),
``sigma_l`` (std of the depth, m), ``nis``, ``rejected`` (its gate left the normal out);
and ``gain`` (the observer's alpha of the line;
NaN with method filter, which has no gain) and ``method``. :attr:`last` keeps the latest
result of each core (``{'observer': ..., 'filter': ...}``) for comparisons (replay
``--compare``).

Input rejected by the observer (ValueError) is not given to the filter, so the two see the
same messages; they apply the same checks (stamp order, finite, unit, duplicate ids). Should
the filter alone refuse one, the error is raised only when the filter is the method in use.
"""

import inspect
import math

import numpy as np

from .estimator import Estimator
from .extrinsic import Extrinsic
from .line_filter import LineFilter

#: The values of ``method``.
METHODS = ('observer', 'filter')
#: Parameters given to both cores.
SHARED = ('initial_depth', 'id_timeout', 'max_gap', 'odom_hold')
#: Parameters of the filter alone (set_params of LineFilter).
FILTER_ONLY = ('noise_h', 'noise_twist', 'converged_std', 'gate_nis', 'gate_angle',
               'adapt_twist')
_FD = {k: p.default for k, p in inspect.signature(LineFilter).parameters.items()}


class MethodEstimator:
    """Observer and line filter fed with the same messages; ``method`` selects the output."""

    def __init__(self, extrinsic=None, method='observer', noise_h=_FD['noise_h'],
                 noise_twist=_FD['noise_twist'], converged_std=_FD['converged_std'],
                 gate_nis=_FD['gate_nis'], gate_angle=_FD['gate_angle'],
                 adapt_twist=_FD['adapt_twist'], buffer_duration=5.0, both=True,
                 **estimator_kw):
        """Create both cores; ``estimator_kw`` go to :class:`Estimator` (shared ones to both).

        ``noise_h`` (rad), ``noise_twist`` (relative), ``converged_std``, ``gate_nis``,
        ``gate_angle`` (rad) and ``adapt_twist`` are the filter's
        (:class:`LineFilter`, whose defaults they take). ``both`` False: only the core of
        ``method`` is fed (an offline replay that needs neither a switch nor the other's
        status; its results are the same, the cores being independent); :attr:`last` then
        holds None for the other, and the observer's result NaN uncertainty.
        """
        self.extrinsic = extrinsic if extrinsic is not None else Extrinsic()
        self.observer = Estimator(self.extrinsic, buffer_duration=buffer_duration,
                                  **estimator_kw)
        shared = {k: estimator_kw[k] for k in SHARED if k in estimator_kw}
        self.filter = LineFilter(self.extrinsic, noise_h=noise_h, noise_twist=noise_twist,
                                 converged_std=converged_std, gate_nis=gate_nis,
                                 gate_angle=gate_angle, adapt_twist=adapt_twist,
                                 buffer_duration=buffer_duration, **shared)
        self.method = self._check_method(method)
        self.both = bool(both)
        self.last = {'observer': None, 'filter': None}
        self.filter_errors = 0          # messages the filter alone refused

    @staticmethod
    def _check_method(method):
        if method not in METHODS:
            raise ValueError(f"method must be one of {', '.join(METHODS)}; got {method!r}")
        return str(method)

    # the observer's attributes the node and the replay report
    @property
    def alpha(self):
        """The observer's initial gain."""
        return self.observer.alpha

    @property
    def alpha_final(self):
        """The observer's final gain of the schedule."""
        return self.observer.alpha_final

    @property
    def resets(self):
        """Intervals reset by the core in use."""
        return (self.observer if self.method == 'observer' else self.filter).resets

    def set_params(self, method=None, **kw):
        """Change parameters at run time; ValueError (and no change) if one is out of range.

        ``method``: 'observer' or 'filter'; the other names are those of
        :meth:`Estimator.set_params` and :meth:`LineFilter.set_params`.
        """
        if method is not None:
            method = self._check_method(method)
        obs = {k: v for k, v in kw.items() if k not in FILTER_ONLY}
        flt = {k: v for k, v in kw.items() if k in FILTER_ONLY or k in SHARED}
        # check everything before changing anything, on throw-away cores
        LineFilter(self.extrinsic, **dict({k: getattr(self.filter, k)
                                           for k in FILTER_ONLY + SHARED}, **flt))
        try:
            Estimator(self.extrinsic).set_params(**obs)
        except TypeError as exc:
            raise ValueError(f'unknown parameter: {exc}') from None
        self.observer.set_params(**obs)
        if flt:
            self.filter.set_params(**flt)
        if method is not None:
            self.method = method

    def reset(self):
        """Reset both cores (time went back, :mod:`.timegate`): tracks and odometry dropped."""
        self.observer.reset()
        self.filter.reset()
        self.last = {'observer': None, 'filter': None}

    def add_odom(self, t, v_base, w_base):
        """Buffer an odometry twist (base_link) in both cores; ValueError if rejected."""
        if not self.both and self.method == 'filter':
            self.filter.add_odom(t, v_base, w_base)
            return
        self.observer.add_odom(t, v_base, w_base)
        if not self.both:
            return
        try:
            self.filter.add_odom(t, v_base, w_base)
        except ValueError:
            self.filter_errors += 1
            if self.method == 'filter':
                raise

    def add_normals(self, t, ids, h):
        """Process a normals message in both cores; return the selected one's result.

        See the module docstring for the keys. ValueError: the message is dropped.
        """
        if not self.both and self.method == 'filter':
            ro, rf = None, self.filter.add_normals(t, ids, h)
        else:
            ro = self.observer.add_normals(t, ids, h)
        try:
            if self.both:
                rf = self.filter.add_normals(t, ids, h)
            elif self.method == 'observer':
                rf = None
        except ValueError:
            self.filter_errors += 1
            self.last = {'observer': ro, 'filter': None}
            if self.method == 'filter':
                raise
            rf = None
        self.last = {'observer': ro, 'filter': rf}
        if self.method == 'filter':
            out = dict(rf)
            out['gain'] = np.full(len(rf['ids']), math.nan)
        else:
            out = dict(ro)
            n = len(ro['ids'])
            for key, shape in (('std_max', (n,)), ('info_eig', (n, 4)), ('sigma_l', (n,)),
                               ('nis', (n,))):
                out[key] = rf[key] if rf is not None else np.full(shape, math.nan)
            out['rejected'] = rf['rejected'] if rf is not None else np.zeros(n, bool)
        out['method'] = self.method
        return out

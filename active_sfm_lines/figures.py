"""Figures in the style of the paper (Fig. 3 panels, velocity comparison), as PNG files."""

import os

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def _save(fig, path):
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def fig3(res, path, run=0, title=''):
    """Four panels of Fig. 3: states, error, velocities, eigenvalues of Omega Omega^T."""
    t = res.t
    fig, ax = plt.subplots(2, 2, figsize=(12, 8))
    a = ax[0, 0]
    N = res.error.shape[2]
    for j in range(N):
        for c, lab in enumerate('xyz'):
            a.plot(t, res.true['h'][:, run, j, c], f'C{c}', lw=1, label=f'h_{lab}' if j == 0
                   else None)
            a.plot(t, res.est['h'][:, run, j, c], f'C{c}--', lw=1)
        for c in range(2):
            a.plot(t, res.true['chi_ab'][:, run, j, c], f'C{3 + c}', lw=1,
                   label=f'chi_{"ab"[c]}' if j == 0 else None)
            a.plot(t, res.est['chi_ab'][:, run, j, c], f'C{3 + c}--', lw=1)
    a.set_title('(a) real (solid) and estimated (dashed) state')
    a.set_xlabel('t (s)')
    a.legend(fontsize=7, ncol=2)
    a = ax[0, 1]
    for j in range(N):
        a.semilogy(t, np.maximum(res.error[:, run, j], 1e-16), label=f'line {j}')
    a.axhline(0.01, color='k', lw=0.5, ls=':')
    a.set_title('(b) estimation error ||L - L_est||')
    a.set_xlabel('t (s)')
    a.legend(fontsize=7)
    a = ax[1, 0]
    for c, lab in enumerate('xyz'):
        a.plot(t, res.nu[:, run, c], f'C{c}', label=f'nu_{lab}')
        a.plot(t, res.omega[:, run, c], f'C{c}--', label=f'omega_{lab}')
    a.plot(t, np.linalg.norm(res.nu[:, run], axis=-1), 'k', lw=1.5, label='|nu|')
    a.set_title('(c) camera linear (solid) and angular (dashed) velocity, paper convention')
    a.set_xlabel('t (s)')
    a.legend(fontsize=7, ncol=3)
    a = ax[1, 1]
    for c in range(2):
        a.plot(t, res.sigma2[:, run, c], f'C{c}', label=f'sigma_{c + 1}^2')
        if np.all(np.isfinite(res.best_sigma2[run])):
            a.axhline(res.best_sigma2[run, c], color=f'C{c}', ls=':', lw=1,
                      label=f'best reachable sigma_{c + 1}^2')
    a.set_title('(d) eigenvalues of Omega Omega^T (mean over lines)')
    a.set_xlabel('t (s)')
    a.legend(fontsize=7)
    if title:
        fig.suptitle(title)
    return _save(fig, path)


def velocity_comparison(results, path):
    """|nu| and eigenvalues for several law variants: {label: SimResult}."""
    fig, ax = plt.subplots(1, 2, figsize=(12, 4))
    for i, (lab, r) in enumerate(results.items()):
        ax[0].semilogy(r.t, np.linalg.norm(r.nu[:, 0], axis=-1), f'C{i}', label=lab)
        for c in range(2):
            ax[1].plot(r.t, r.sigma2[:, 0, c], f'C{i}', ls='-' if c == 0 else '--',
                       label=f'{lab} sigma_{c + 1}^2')
        if np.isfinite(r.diverged_at[0]):
            ax[0].axvline(r.diverged_at[0], color=f'C{i}', ls=':', lw=1)
    ax[0].set_title('|nu| (log scale); dotted: |nu| passed nu_abort, run halted')
    ax[0].set_xlabel('t (s)')
    ax[0].legend(fontsize=8)
    ax[1].set_title('eigenvalues of Omega Omega^T')
    ax[1].set_xlabel('t (s)')
    ax[1].legend(fontsize=7)
    return _save(fig, path)

"""PNG plots shaped like the paper's Figs. 12-15, written with matplotlib (Agg backend)."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from pmlsm_coordinator.coupling import synergistic_errors  # noqa: E402

from .engine import Trace  # noqa: E402

UM, MM = 1e6, 1e3


def _sync_labels(names: list[str]) -> list[str]:
    n = len(names)
    return [f'E{i + 1}{(i + 1) % n + 1}' for i in range(n)]


def _text(title: str) -> str:
    """A title drawn as it is written (a scenario name like 'a_$x_$' is no TeX)."""
    return title.replace('$', r'\$')


def plot_tracking(trace: Trace, names: list[str], title: str, path: Path, zoom_um: float = 10.0) -> Path:
    """(a) positions, (b) tracking errors, (c) synergistic errors; right column zoomed in, um."""
    e = trace.reference[:, None] - trace.position
    sync = synergistic_errors(e)
    fig, ax = plt.subplots(3, 2, figsize=(13, 9), sharex=True)
    ax[0, 0].plot(trace.t, trace.reference * MM, 'k--', lw=1, label='reference')
    for i, name in enumerate(names):
        ax[0, 0].plot(trace.t, trace.position[:, i] * MM, lw=1, label=name)
    ax[0, 0].set_ylabel('position (mm)')
    ax[0, 0].legend(loc='upper right', fontsize=8)
    ax[0, 0].set_title('(a) position tracking')
    late = trace.t > 0.1
    for i, name in enumerate(names):
        ax[0, 1].plot(trace.t[late], trace.position[late, i] * MM - trace.reference[late] * MM, lw=0.8, label=name)
    ax[0, 1].set_ylim(-zoom_um / 1e3 * 50, zoom_um / 1e3 * 50)
    ax[0, 1].set_ylabel('y - r (mm)')
    ax[0, 1].set_title('(a) detail')
    for col, lim in ((0, None), (1, zoom_um)):
        for i, name in enumerate(names):
            ax[1, col].plot(trace.t, e[:, i] * UM, lw=0.8, label=f'e{i + 1}')
        for i, label in enumerate(_sync_labels(names)):
            ax[2, col].plot(trace.t, sync[:, i] * UM, lw=0.8, label=label)
        if lim:
            ax[1, col].set_ylim(-lim, lim)
            ax[2, col].set_ylim(-lim, lim)
    ax[1, 0].set_ylabel('tracking error (um)')
    ax[2, 0].set_ylabel('synergistic error (um)')
    ax[1, 0].set_title('(b) tracking errors')
    ax[1, 1].set_title(f'(b) detail, +-{zoom_um:g} um')
    ax[2, 0].set_title('(c) synergistic errors')
    ax[2, 1].set_title(f'(c) detail, +-{zoom_um:g} um')
    ax[1, 1].legend(loc='upper right', fontsize=8)
    ax[2, 1].legend(loc='upper right', fontsize=8)
    for a in ax[2]:
        a.set_xlabel('time (s)')
    for a in ax.flat:
        a.grid(True, lw=0.3)
    fig.suptitle(_text(title))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_drive(trace: Trace, names: list[str], true_mass: list[float], true_friction: list[float],
               title: str, path: Path) -> Path:
    """Thrust commands, coupling gains and compensation, identified M and B."""
    fig, ax = plt.subplots(4, 1, figsize=(11, 10), sharex=True)
    for i, name in enumerate(names):
        ax[0].plot(trace.t, trace.force_cmd[:, i], lw=0.8, label=name)
        ax[1].plot(trace.t, trace.gain[:, i], lw=0.8, label=f'gain {name}')
        ax[2].plot(trace.t, trace.mass_hat[:, i], lw=1, label=f'M_hat {name}')
        ax[2].axhline(true_mass[i], color=f'C{i}', ls=':', lw=1)
        ax[3].plot(trace.t, trace.friction_hat[:, i], lw=1, label=f'B_hat {name}')
        ax[3].axhline(true_friction[i], color=f'C{i}', ls=':', lw=1)
    ax[0].set_ylabel('thrust command (N)')
    ax[1].set_ylabel('coupling gain (-)')
    ax[2].set_ylabel('M (kg), dotted: true')
    ax[3].set_ylabel('B (N s/m), dotted: true')
    ax[3].set_xlabel('time (s)')
    for a in ax:
        a.grid(True, lw=0.3)
        a.legend(loc='upper right', fontsize=8)
    fig.suptitle(_text(title))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_comparison(traces: dict[str, Trace], title: str, path: Path) -> Path:
    """Synergistic errors of several strategies side by side (one row per strategy), um."""
    fig, ax = plt.subplots(len(traces), 1, figsize=(11, 2.6 * len(traces)), sharex=True, squeeze=False)
    for row, (label, trace) in enumerate(traces.items()):
        sync = synergistic_errors(trace.reference[:, None] - trace.position)
        for i in range(sync.shape[1]):
            ax[row, 0].plot(trace.t, sync[:, i] * UM, lw=0.8, label=f'E{i + 1}')
        ax[row, 0].set_ylabel(f'{label}\nE (um)')
        ax[row, 0].grid(True, lw=0.3)
        peak = np.abs(sync).max() * UM
        ax[row, 0].set_title(f'{label}: peak |E| = {peak:.0f} um', fontsize=9)
    ax[-1, 0].set_xlabel('time (s)')
    fig.suptitle(_text(title))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path

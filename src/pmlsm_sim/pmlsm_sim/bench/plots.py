"""PNG plots shaped like the paper's Figs. 12-15, written with matplotlib (Agg backend)."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from pmlsm_coordinator.coupling import synergistic_errors  # noqa: E402

from pmlsm_sim.bench.engine import Trace  # noqa: E402

UM, MM = 1e6, 1e3
DETAIL_BIN_S = 0.02          # the +-10 um details summarise each 20 ms


def binned_envelope(t: np.ndarray, x: np.ndarray, width_s: float) -> tuple[np.ndarray, ...]:
    """(bin centre time s, min, mean, max) of ``x`` over consecutive bins of ``width_s``
    (the last, shorter bin too)."""
    dt = float(t[1] - t[0]) if t.size > 1 else width_s
    k = max(int(round(width_s / dt)), 1)
    starts = np.arange(0, x.size, k)
    centres = np.array([t[i:i + k].mean() for i in starts])
    return (centres, np.minimum.reduceat(x, starts), np.add.reduceat(x, starts) / np.diff(np.append(starts, x.size)),
            np.maximum.reduceat(x, starts))


def _sync_labels(names: list[str]) -> list[str]:
    n = len(names)
    return [f'E{i + 1}{(i + 1) % n + 1}' for i in range(n)]


def _text(title: str) -> str:
    """A title drawn as it is written (a scenario name like 'a_$x_$' is no TeX)."""
    return title.replace('$', r'\$')


def first_move_window(t: np.ndarray, reference: np.ndarray, margin: float = 0.5) -> tuple[float, float] | None:
    """The time span of the reference's first move (from its first change to the first
    sample after which it is constant again), widened by ``margin`` of its length on each
    side, s; None if the reference never moves."""
    moving = np.flatnonzero(np.diff(reference) != 0.0)
    if moving.size == 0:
        return None
    gaps = np.flatnonzero(np.diff(moving) > 1)
    first, last = moving[0], moving[gaps[0]] if gaps.size else moving[-1]
    start, end = t[first], t[last + 1]
    pad = margin * (end - start)
    return float(max(t[0], start - pad)), float(min(t[-1], end + pad))


def plot_tracking(trace: Trace, names: list[str], title: str, path: Path, zoom_um: float = 10.0) -> Path:
    """(a) positions, (b) tracking errors, (c) synergistic errors; right column zoomed in, um."""
    e = trace.reference[:, None] - trace.position
    sync = synergistic_errors(e)
    fig, ax = plt.subplots(3, 2, figsize=(13, 9))
    for a in ax.flat:
        if a is not ax[0, 0] and a is not ax[0, 1]:
            a.sharex(ax[0, 0])
    for a in (ax[0, 0], ax[0, 1]):
        a.plot(trace.t, trace.reference * MM, 'k--', lw=1, label='reference')
        for i, name in enumerate(names):
            a.plot(trace.t, trace.position[:, i] * MM, lw=1, label=name)
        a.set_ylabel('position (mm)')
    ax[0, 0].legend(loc='upper right', fontsize=8)
    ax[0, 0].set_title('(a) position tracking')
    window = first_move_window(trace.t, trace.reference)    # the whole run's (a) hides the move itself
    if window is not None:
        ax[0, 1].set_xlim(*window)
        inside = (trace.t >= window[0]) & (trace.t <= window[1])
        low = min(trace.reference[inside].min(), trace.position[inside].min()) * MM
        high = max(trace.reference[inside].max(), trace.position[inside].max()) * MM
        pad = 0.05 * (high - low) or 1.0
        ax[0, 1].set_ylim(low - pad, high + pad)
    ax[0, 1].set_title('(a) detail: the first move')
    for i, name in enumerate(names):
        ax[1, 0].plot(trace.t, e[:, i] * UM, lw=0.8, label=f'e{i + 1}')
    for i, label in enumerate(_sync_labels(names)):
        ax[2, 0].plot(trace.t, sync[:, i] * UM, lw=0.8, label=label)
    # The details: at the encoder's 1 um the raw samples fill a solid band; per bin, the mean
    # (line) and the range (shaded) show both the noise and any bias or drift.
    for row, values, labels in ((1, e, [f'e{i + 1}' for i in range(len(names))]), (2, sync, _sync_labels(names))):
        for i, label in enumerate(labels):
            t_bin, low, mean, high = binned_envelope(trace.t, values[:, i] * UM, DETAIL_BIN_S)
            line, = ax[row, 1].plot(t_bin, mean, lw=0.9, label=label)
            ax[row, 1].fill_between(t_bin, low, high, color=line.get_color(), alpha=0.2, lw=0)
        ax[row, 1].set_ylim(-zoom_um, zoom_um)
    ax[1, 0].set_ylabel('tracking error (um)')
    ax[2, 0].set_ylabel('synergistic error (um)')
    ax[1, 0].set_title('(b) tracking errors')
    detail = f'+-{zoom_um:g} um; per {DETAIL_BIN_S * 1e3:g} ms: mean, and min-max shaded'
    ax[1, 1].set_title(f'(b) detail, {detail}')
    ax[2, 0].set_title('(c) synergistic errors')
    ax[2, 1].set_title(f'(c) detail, {detail}')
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


def convergence_times(t: np.ndarray, converged: np.ndarray) -> list[float | None]:
    """Per axis, the time at which the identifier first declared convergence (Eq. 16), s;
    None for an axis that never converged."""
    out: list[float | None] = []
    for i in range(converged.shape[1]):
        hits = np.flatnonzero(converged[:, i])
        out.append(float(t[hits[0]]) if hits.size else None)
    return out


def estimate_range(values: np.ndarray, converged: np.ndarray, truth: list[float]) -> tuple[float, float]:
    """The y range of an estimate panel: from 0 to 1.5 x the larger of the true values and
    the converged estimates, so that the pre-convergence values of the first move (M_hat
    near 0, B_hat near 1000 N s/m against a true 12-19) do not flatten what matters:
    whether, and to what, the estimates converge."""
    settled = values[converged & np.isfinite(values)]
    top = max(max(truth), float(np.abs(settled).max()) if settled.size else 0.0)
    return 0.0, 1.5 * top if top > 0 else 1.0


def plot_drive(trace: Trace, names: list[str], true_mass: list[float], true_friction: list[float],
               title: str, path: Path) -> Path:
    """Thrust commands, coupling gains, identified M and B against the true values; the
    estimate panels show a range around the truth (values before convergence that fall
    outside it are marked at the panel's edge) and each axis's convergence time."""
    fig, ax = plt.subplots(4, 1, figsize=(11, 10), sharex=True)
    when = convergence_times(trace.t, trace.converged)
    for i, name in enumerate(names):
        ax[0].plot(trace.t, trace.force_cmd[:, i], lw=0.8, label=name)
        ax[1].plot(trace.t, trace.gain[:, i], lw=0.8, label=f'gain {name}')
        settled = 'not converged' if when[i] is None else f'converged at {when[i]:.2f} s'
        for a, values, truth, label in ((ax[2], trace.mass_hat, true_mass, 'M_hat'),
                                        (ax[3], trace.friction_hat, true_friction, 'B_hat')):
            a.plot(trace.t, values[:, i], lw=1, label=f'{label} {name} ({settled})')
            a.axhline(truth[i], color=f'C{i}', ls=':', lw=1)
            if when[i] is not None:
                a.axvline(when[i], color=f'C{i}', ls='--', lw=0.8)
    for a, values, truth, what in ((ax[2], trace.mass_hat, true_mass, 'M (kg)'),
                                   (ax[3], trace.friction_hat, true_friction, 'B (N s/m)')):
        low, high = estimate_range(values, trace.converged, truth)
        a.set_ylim(low, high)
        off = np.isfinite(values) & ((values > high) | (values < low))
        if off.any():
            rows = np.flatnonzero(off.any(axis=1))
            a.plot(trace.t[rows], np.full(rows.size, high * 0.985), 'k|', ms=4)
            a.set_title(f'{what}: {rows.size} samples before convergence off scale (up to '
                        f'{np.nanmax(np.abs(values)):.4g}), marked at the top', fontsize=9)
        a.set_ylabel(f'{what}, dotted: true')
    ax[0].set_ylabel('thrust command (N)')
    ax[1].set_ylabel('coupling gain (-)')
    ax[3].set_xlabel('time (s); dashed: convergence (Eq. 16)')
    for a in ax:
        a.grid(True, lw=0.3)
        a.legend(loc='upper right', fontsize=8)
    fig.suptitle(_text(title))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_comparison(traces: dict[str, Trace], title: str, path: Path, resolution_um: float | None = None) -> Path:
    """Synergistic errors of several strategies, one row per strategy, um, on one shared
    symmetric-log scale (linear within +-10 um), so that 7 um and 4000 um compare at a glance:
    with a scale per row every strategy filled its row alike. The band is the encoder's
    floor, +-2 counts of ``resolution_um``: a difference of two quantised positions."""
    peaks = {label: float(np.abs(synergistic_errors(tr.reference[:, None] - tr.position)).max()) * UM
             for label, tr in traces.items()}
    top = max(max(peaks.values(), default=1.0), 10.0) * 1.5
    fig, ax = plt.subplots(len(traces), 1, figsize=(11, 2.6 * len(traces)), sharex=True, sharey=True,
                           squeeze=False)
    for row, (label, trace) in enumerate(traces.items()):
        sync = synergistic_errors(trace.reference[:, None] - trace.position)
        a = ax[row, 0]
        if resolution_um:
            a.axhspan(-2 * resolution_um, 2 * resolution_um, color='0.85', lw=0, label='encoder floor')
        for i in range(sync.shape[1]):
            a.plot(trace.t, sync[:, i] * UM, lw=0.6, alpha=0.8, label=f'E{i + 1}')
        a.set_yscale('symlog', linthresh=10.0)
        a.set_ylim(-top, top)
        a.set_ylabel(f'{label}\nE (um)')
        a.grid(True, lw=0.3)
        a.set_title(f'{label}: peak |E| = {peaks[label]:.0f} um', fontsize=9)
    ax[0, 0].legend(loc='upper right', fontsize=7, ncol=4)
    ax[-1, 0].set_xlabel('time (s); E on a symmetric-log scale, linear within +-10 um')
    fig.suptitle(_text(title))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path

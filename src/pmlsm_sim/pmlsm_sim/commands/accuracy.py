"""``pmlsm accuracy``: the paper cases over several seeds of the random load, against targets.

Runs ``paper-{noload,spring}-{parallel,acc,vgacc}`` in the engine for every seed (the paper
scenarios carry the bench's random force, mean 0 N, variance 2 N^2, drawn per sample from
the seed), takes the worst value over seeds and axes of every ``metrics.json`` figure, and
checks them against the accuracy targets the project set itself (issue 5):

* VG-ACC steady state: max |e| <= 4 um, max |E| <= 5 um, mean |e| <= 1.2 um;
* transients: peak |E| of VG-ACC <= 0.7 x ACC's, ACC's <= 0.5 x parallel's, with the
  steady-state figures of VG-ACC no worse than ACC's;
* overshoot <= 20 um and settling (to +-20 um) <= 150 ms after every step (coupled strategies);
* identification (VG-ACC, whose gains use it): M_hat within 5 % and B_hat within 25 % of the
  simulated mover's values, on every axis, and every axis's estimate marked converged by the
  end of the run (the schedule and the move planning use only those).

Each target prints its figure and ``ok`` or ``NOT MET``; nothing is hidden when a target fails.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from pmlsm_sim.bench.engine import Engine
from pmlsm_sim.bench.scenario import load_scenario
from pmlsm_sim.commands.distributed import run_jobs

CASES = ('noload', 'spring')
STRATEGIES = ('parallel', 'acc', 'vgacc')
FIGURES = ('ss_max_abs_e_um', 'ss_max_abs_E_um', 'ss_mean_abs_e_um', 'peak_abs_E_um', 'overshoot_um', 'settling_ms')
LABELS = {'ss_max_abs_e_um': 'tracking error, ss max (um)', 'ss_max_abs_E_um': 'synergistic error, ss max (um)',
          'ss_mean_abs_e_um': 'tracking error, ss mean (um)', 'peak_abs_E_um': 'synergistic error, peak (um)',
          'overshoot_um': 'overshoot (um)', 'settling_ms': 'settling to 20 um (ms)',
          'mass_error_pct': 'M_hat error, largest (%)', 'friction_error_pct': 'B_hat error, largest (%)',
          'unconverged_axes': 'axes not converged at the end, worst run'}


def _run(args: tuple[str, int, float]) -> dict:
    name, seed, duration_s = args
    sc = load_scenario(name, {'seed': seed, 'duration_s': duration_s})
    result = Engine(sc).run()
    axes = result.metrics['axes']
    true_m = np.array([m.mass_kg for m in sc.motors])
    true_b = np.array([m.viscous_friction_Nspm for m in sc.motors])
    m_hat = np.array([a['M_hat_kg'] if a['M_hat_kg'] is not None else np.nan for a in axes])
    b_hat = np.array([a['B_hat_Nspm'] if a['B_hat_Nspm'] is not None else np.nan for a in axes])
    row = {k: [a[k] for a in axes] for k in FIGURES}
    row['mass_error_pct'] = (100 * np.abs(m_hat / true_m - 1)).tolist()
    row['friction_error_pct'] = (100 * np.abs(b_hat / true_b - 1)).tolist()
    row['unconverged_axes'] = [int(np.count_nonzero(~np.asarray(result.extra['identifier_converged'])))]
    return {'scenario': name, 'seed': seed, **row}


def _worst(values: list) -> float:
    """Largest value; None (not settled, no steady state) and NaN count as infinitely bad."""
    out = [float('inf') if v is None or not np.isfinite(v) else float(v) for v in values]
    return max(out)


def accuracy(seeds: list[int], duration_s: float = 10.0, workers: int | None = None,
             scheduler: str | None = None, progress: bool = True) -> dict:
    """{case: {strategy: {figure: worst over seeds and axes}}} plus the per-run rows (the runs
    on Dask, :func:`.distributed.run_jobs`)."""
    jobs = [(f'paper-{case}-{strategy}', seed, duration_s) for case in CASES for strategy in STRATEGIES
            for seed in seeds]
    rows = run_jobs(_run, jobs, workers=workers, scheduler=scheduler, label='accuracy', progress=progress)
    worst: dict = {}
    for case in CASES:
        worst[case] = {}
        for strategy in STRATEGIES:
            mine = [r for r in rows if r['scenario'] == f'paper-{case}-{strategy}']
            worst[case][strategy] = {k: _worst([v for r in mine for v in r[k]]) for k in LABELS}
    return {'seeds': list(seeds), 'duration_s': duration_s, 'worst': worst, 'runs': rows}


@dataclass(frozen=True)
class Target:
    text: str
    figure: Callable[[dict], float]       # worst -> the figure compared
    limit: Callable[[dict], float]        # worst -> the bound it must not exceed


def targets() -> list[Target]:
    out = []
    for case in CASES:
        for key, bound in (('ss_max_abs_e_um', 4.0), ('ss_max_abs_E_um', 5.0), ('ss_mean_abs_e_um', 1.2)):
            out.append(Target(f'{case}: VG-ACC {LABELS[key]} <= {bound:g}',
                              lambda w, c=case, k=key: w[c]['vgacc'][k], lambda w, b=bound: b))
        out.append(Target(f'{case}: VG-ACC peak |E| <= 0.7 x ACC\'s',
                          lambda w, c=case: w[c]['vgacc']['peak_abs_E_um'],
                          lambda w, c=case: 0.7 * w[c]['acc']['peak_abs_E_um']))
        out.append(Target(f'{case}: ACC peak |E| <= 0.5 x parallel\'s',
                          lambda w, c=case: w[c]['acc']['peak_abs_E_um'],
                          lambda w, c=case: 0.5 * w[c]['parallel']['peak_abs_E_um']))
        for key in ('ss_max_abs_e_um', 'ss_max_abs_E_um', 'ss_mean_abs_e_um'):
            out.append(Target(f'{case}: VG-ACC {LABELS[key]} no worse than ACC\'s',
                              lambda w, c=case, k=key: w[c]['vgacc'][k], lambda w, c=case, k=key: w[c]['acc'][k]))
        for strategy in ('acc', 'vgacc'):
            out.append(Target(f'{case}: {strategy} overshoot <= 20 um', lambda w, c=case, s=strategy:
                              w[c][s]['overshoot_um'], lambda w: 20.0))
            out.append(Target(f'{case}: {strategy} settling <= 150 ms', lambda w, c=case, s=strategy:
                              w[c][s]['settling_ms'], lambda w: 150.0))
        out.append(Target(f'{case}: VG-ACC M_hat within 5 %', lambda w, c=case: w[c]['vgacc']['mass_error_pct'],
                          lambda w: 5.0))
        out.append(Target(f'{case}: VG-ACC B_hat within 25 %', lambda w, c=case: w[c]['vgacc']['friction_error_pct'],
                          lambda w: 25.0))
        out.append(Target(f'{case}: VG-ACC every axis converged', lambda w, c=case: w[c]['vgacc']['unconverged_axes'],
                          lambda w: 0.0))
    return out


def check(result: dict) -> list[dict]:
    """Every target with its figure, bound and whether it is met."""
    w = result['worst']
    rows = []
    for t in targets():
        figure, limit = t.figure(w), t.limit(w)
        rows.append({'target': t.text, 'figure': figure, 'limit': limit, 'met': bool(figure <= limit)})
    return rows


def table(result: dict) -> str:
    """Markdown: the worst figures per case and strategy, then the targets."""
    seeds = result['seeds']
    lines = [f'Worst over seeds {seeds[0]}-{seeds[-1]} ({len(seeds)} runs each) and the three axes, '
             f'{result["duration_s"]:g} s per run:', '']
    for case in CASES:
        lines += [f'| {case} | ' + ' | '.join(STRATEGIES) + ' |', '|---' * (len(STRATEGIES) + 1) + '|']
        for key, label in LABELS.items():
            cells = []
            for strategy in STRATEGIES:
                v = result['worst'][case][strategy].get(key)
                cells.append('-' if v is None else ('n/a' if not np.isfinite(v) else f'{v:.3g}'))
            lines.append(f'| {label} | ' + ' | '.join(cells) + ' |')
        lines.append('')
    lines.append('Targets:')
    for row in check(result):
        lines.append(f'- {row["target"]}: {row["figure"]:.3g} (bound {row["limit"]:.3g}) '
                     f'{"ok" if row["met"] else "NOT MET"}')
    return '\n'.join(lines)

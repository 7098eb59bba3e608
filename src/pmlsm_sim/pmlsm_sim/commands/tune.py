"""``pmlsm tune STRATEGY``: search the cross-coupling gains with optuna, on the Dask engine.

What is searched: the coupling PID's K_p and K_i (``coupling.kp``, ``coupling.ki``), and for
VG-ACC also the fuzzy schedule's gain range (``fuzzy.gain_min``, ``fuzzy.gain_max``) and its
error scale (``fuzzy.error_scale_m``).

How a candidate is scored: the paper scenario of the strategy (``paper-noload-STRATEGY``,
which carries the bench's random force) is run in the engine over every *case*: each seed
of the random load (1..``seeds``) with the catalogue motors and with each of ``draws`` model
draws like ``pmlsm sweep``'s (masses +-30 %, frictions +-50 %, force constants +-10 %, drawn
from ``draw_seed``). A figure of a candidate is its worst over the cases and the axes.

* The objective (minimised) is a metrics.json figure, by default ``peak_abs_E_um``: the
  peak synergistic error, which the moves set.
* It is constrained: the steady-state mean |e| (``ss_mean_abs_e_um``) may be no worse than
  the untuned strategy's on the same cases (plus ``slack_um``), and every case must be
  stable: no fault, every axis settled after every move, steady-state max |e| below 50 um
  (a candidate that rings, as a fixed K_p of 2.5 does, is infeasible).

The optimiser is optuna's TPE sampler (seeded, with the constraints), asked for a batch of
candidates at a time whose runs go to Dask together (:func:`.distributed.run_jobs`), so the
search is the same for the same seeds wherever it runs. The untuned gains are the first
candidate. The result: the best feasible gains, the Pareto front of peak |E| against
steady-state mean |e| over the stable candidates (a table and ``pareto.png``), every
candidate in ``tune.json``, and ``tuned-params.yaml``, a ROS parameter file for the
coordinator that ``pmlsm launch --params-file`` and ``pmlsm run --params-file`` take.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pmlsm_sim.bench.engine import Engine
from pmlsm_sim.bench.errors import InputError
from pmlsm_sim.bench.scenario import load_scenario
from pmlsm_sim.commands.distributed import Runner
from pmlsm_sim.commands.sweep import Spread, drawn_scenario, draws, summary

#: What is searched per strategy: parameter -> (low, high, log scale). The fuzzy gain range
#: is searched as gain_min and the span gain_max - gain_min, so every candidate is valid.
SPACE = {
    'acc': {'coupling.kp': (0.05, 3.0, True), 'coupling.ki': (0.0, 100.0, False)},
    'vgacc': {'coupling.kp': (0.05, 3.0, True), 'coupling.ki': (0.0, 100.0, False),
              'fuzzy.gain_min': (0.1, 1.5, False), 'fuzzy.gain_span': (0.0, 5.0, False),
              'fuzzy.error_scale_m': (1e-4, 1e-2, True)},
}
OBJECTIVES = ('peak_abs_E_um', 'ss_max_abs_E_um', 'ss_max_abs_e_um', 'ss_mean_abs_e_um', 'overshoot_um',
              'settling_ms')
CONSTRAINED = 'ss_mean_abs_e_um'
UNSTABLE_UM = 50.0


@dataclass(frozen=True)
class TuneSettings:
    """A tuning run (see the module docstring)."""

    strategy: str
    trials: int = 40
    seeds: int = 2
    draws: int = 2
    draw_seed: int = 0
    duration_s: float = 5.0
    objective: str = 'peak_abs_E_um'
    slack_um: float = 0.0
    seed: int = 0
    batch: int = 4

    def __post_init__(self) -> None:
        if self.strategy not in SPACE:
            raise InputError(f'strategy {self.strategy!r}: tunable strategies are {", ".join(SPACE)}')
        if self.objective not in OBJECTIVES:
            raise InputError(f'--objective {self.objective!r}; allowed: {", ".join(OBJECTIVES)}')

    @property
    def scenario(self) -> str:
        return f'paper-noload-{self.strategy}'


def sections(params: dict[str, float]) -> dict[str, dict]:
    """Scenario sections of a candidate: ``{'coupling': {...}, 'fuzzy': {...}}``."""
    out: dict[str, dict] = {}
    for name, value in params.items():
        group, field = name.split('.')
        if field == 'gain_span':
            continue
        out.setdefault(group, {})[field] = float(value)
    if 'fuzzy.gain_span' in params:
        out['fuzzy']['gain_max'] = float(params['fuzzy.gain_min'] + params['fuzzy.gain_span'])
    return out


def untuned(settings: TuneSettings) -> dict[str, float]:
    """The strategy's own gains as a candidate of the search space."""
    sc = load_scenario(settings.scenario)
    out = {}
    for name in SPACE[settings.strategy]:
        group, field = name.split('.')
        if field == 'gain_span':
            out[name] = sc.fuzzy.gain_max - sc.fuzzy.gain_min
        else:
            out[name] = float(getattr(getattr(sc, group), field))
    return out


def cases(settings: TuneSettings) -> list[tuple[int, list | None]]:
    """(load seed, motor factors or None) of every case a candidate is scored over."""
    n_axes = load_scenario(settings.scenario).axes
    models: list[list | None] = [None] + [f.tolist() for f in draws(settings.draws, n_axes, Spread(),
                                                                    settings.draw_seed)]
    return [(seed, factors) for seed in range(1, settings.seeds + 1) for factors in models]


def _evaluate(job: tuple) -> dict:
    """One case of one candidate: its worst-over-axes figures (:func:`.sweep.summary`);
    ``job`` carries the scenario's mapping, not its name (a remote worker has no file)."""
    source, duration_s, seed, factors, candidate = job
    sc = drawn_scenario(source, duration_s, None if factors is None else np.array(factors), seed, sections(candidate))
    result = Engine(sc).run()
    return summary(result.metrics, result.extra['faults'], UNSTABLE_UM)


def score(rows: list[dict]) -> dict:
    """A candidate's figures: the worst over its cases (inf where a case did not settle)."""
    out = {key: max(float('inf') if r[key] is None else float(r[key]) for r in rows) for key in OBJECTIVES}
    out['stable'] = all(r['stable'] for r in rows)
    out['faults'] = sum(r['faults'] for r in rows)
    return out


def pareto_front(trials: list[dict]) -> list[dict]:
    """The stable trials no other stable trial beats on both peak |E| and ss mean |e|."""
    stable = [t for t in trials if t['figures']['stable']]
    front = []
    for t in stable:
        a = (t['figures']['peak_abs_E_um'], t['figures'][CONSTRAINED])
        if not any((o['figures']['peak_abs_E_um'], o['figures'][CONSTRAINED]) != a
                   and o['figures']['peak_abs_E_um'] <= a[0] and o['figures'][CONSTRAINED] <= a[1] for o in stable):
            front.append(t)
    return sorted(front, key=lambda t: t['figures']['peak_abs_E_um'])


def tune(settings: TuneSettings, workers: int | None = None, scheduler: str | None = None,
         progress: bool = True) -> dict:
    """Run the search; return {'settings', 'cases', 'untuned', 'trials', 'best', 'front'}."""
    import optuna  # deferred: optuna (heavy, optional), only for pmlsm tune
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    space = SPACE[settings.strategy]
    the_cases = cases(settings)
    trials: list[dict] = []
    baseline: dict = {}

    sampler = optuna.samplers.TPESampler(seed=settings.seed, n_startup_trials=8)
    study = optuna.create_study(direction='minimize', sampler=sampler)
    study.enqueue_trial(untuned(settings))
    source = load_scenario(settings.scenario).source
    asked = 0
    with Runner(workers, scheduler, settings.batch * len(the_cases)) as runner:     # one cluster for the search
        while asked < settings.trials:
            batch = [study.ask() for _ in range(min(settings.batch, settings.trials - asked))]
            asked += len(batch)
            candidates = [{name: trial.suggest_float(name, low, high, log=log)
                           for name, (low, high, log) in space.items()} for trial in batch]
            jobs = [(source, settings.duration_s, seed, factors, params)
                    for params in candidates for seed, factors in the_cases]
            rows = runner.map(_evaluate, jobs, progress=progress,
                              label=f'tune {settings.strategy}: trials {asked - len(batch) + 1}-{asked} of '
                                    f'{settings.trials}')
            for j, (trial, params) in enumerate(zip(batch, candidates)):
                figures = score(rows[j * len(the_cases):(j + 1) * len(the_cases)])
                if not baseline:                                  # the first candidate: the untuned gains
                    baseline = figures
                limit = baseline[CONSTRAINED] + settings.slack_um
                violation = [figures[CONSTRAINED] - limit if math.isfinite(figures[CONSTRAINED]) else 1e9,
                             0.0 if figures['stable'] else 1.0]
                trial.set_constraint('ss_mean_abs_e_um_over_untuned', violation[0])   # feasible when <= 0
                trial.set_constraint('unstable', violation[1])
                value = figures[settings.objective]
                study.tell(trial, value if math.isfinite(value) else 1e12)
                trials.append({'number': trial.number, 'params': params, 'sections': sections(params),
                               'figures': figures, 'feasible': all(v <= 0 for v in violation)})
    feasible = [t for t in trials if t['feasible']]
    best = min(feasible, key=lambda t: (t['figures'][settings.objective], t['number'])) if feasible else None
    return {'settings': vars(settings), 'cases': the_cases, 'untuned': trials[0], 'trials': trials, 'best': best,
            'front': pareto_front(trials)}


def _cell(value: float) -> str:
    return 'inf' if not math.isfinite(value) else (f'{value:.2f}' if abs(value) < 10 else f'{value:.0f}')


def _gains(params: dict[str, float]) -> str:
    """A candidate's gains as the scenario takes them (gain_max, not the searched span)."""
    return ', '.join(f'{name} {value:.4g}' for group in sections(params).values() for name, value in group.items())


def table(result: dict) -> str:
    """The result as Markdown: untuned, best, and the Pareto front."""
    s = result['settings']
    objective = s['objective']
    lines = [f"tune {s['strategy']} on {s['scenario'] if 'scenario' in s else 'paper-noload-' + s['strategy']}: "
             f"{len(result['trials'])} candidates x {len(result['cases'])} cases ({s['seeds']} load seeds x "
             f"{1 + s['draws']} motor models), {s['duration_s']:g} s each; objective {objective}, "
             f"subject to {CONSTRAINED} <= untuned + {s['slack_um']:g} um and stable", '',
             f'| candidate | gains | stable | {objective} | {CONSTRAINED} | feasible |', '|---|---|---|---|---|---|']

    def row(label: str, t: dict) -> str:
        f = t['figures']
        return (f"| {label} | {_gains(t['params'])} | {'yes' if f['stable'] else 'NO'} | {_cell(f[objective])} | "
                f"{_cell(f[CONSTRAINED])} | {'yes' if t['feasible'] else 'no'} |")
    lines.append(row('untuned', result['untuned']))
    if result['best'] is not None:
        lines.append(row(f"best (#{result['best']['number']})", result['best']))
    lines += ['', 'Pareto front (stable candidates: peak |E| against steady-state mean |e|):', '',
              '| # | gains | peak_abs_E_um | ss_mean_abs_e_um | feasible |', '|---|---|---|---|---|']
    for t in result['front']:
        f = t['figures']
        lines.append(f"| {t['number']} | {_gains(t['params'])} | {_cell(f['peak_abs_E_um'])} | "
                     f"{_cell(f[CONSTRAINED])} | {'yes' if t['feasible'] else 'no'} |")
    if result['best'] is None:
        lines.append('\nno candidate met the constraints (not even the untuned gains: see tune.json)')
    else:
        gain = result['untuned']['figures'][objective] - result['best']['figures'][objective]
        lines.append(f"\nbest: {objective} {_cell(result['best']['figures'][objective])} against "
                     f"{_cell(result['untuned']['figures'][objective])} untuned ({_cell(gain)} better)")
    return '\n'.join(lines)


def parameter_file(result: dict) -> dict:
    """The best gains as a ROS parameter file for the coordinator (None: no feasible one)."""
    if result['best'] is None:
        return {}
    return {'coordinator': {'ros__parameters': result['best']['sections']}}


def plot(result: dict, path: Path) -> Path:
    """peak |E| against steady-state mean |e| of every candidate, the front and the untuned gains."""
    # deferred: matplotlib, only where the plot is asked for (its backend chosen before pyplot loads)
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt  # deferred: as above
    fig, ax = plt.subplots(figsize=(7, 4.5))

    def point(t: dict) -> tuple[float, float]:
        return t['figures'][CONSTRAINED], t['figures']['peak_abs_E_um']

    def finite(p: tuple[float, float]) -> bool:
        return all(math.isfinite(v) for v in p)
    stable = [point(t) for t in result['trials'] if t['figures']['stable'] and finite(point(t))]
    u = result['untuned']['figures']
    # The view: the front, the untuned gains and the stable candidates near them (up to 1.3 x
    # their ss mean |e|, 2 x their peak |E|); far-off candidates (ringing ones are off by
    # orders of magnitude) would hide the front, so they are counted instead of drawn.
    front_pts = [point(t) for t in result['front'] if finite(point(t))]
    anchor = front_pts + [(u[CONSTRAINED], u['peak_abs_E_um'])]
    x_cap = 1.3 * max(p[0] for p in anchor)
    y_cap = 2.0 * max(p[1] for p in anchor)
    near = [p for p in stable if p[0] <= x_cap and p[1] <= y_cap]
    xs, ys = [p[0] for p in near + anchor], [p[1] for p in near + anchor]
    pad_x, pad_y = 0.1 * (max(xs) - min(xs)) or 0.05, 0.1 * (max(ys) - min(ys)) or 5.0
    xlim, ylim = (min(xs) - pad_x, max(xs) + pad_x), (min(ys) - pad_y, max(ys) + pad_y)
    unstable = [point(t) for t in result['trials'] if not t['figures']['stable']]
    inside = [p for p in unstable if finite(p) and xlim[0] <= p[0] <= xlim[1] and ylim[0] <= p[1] <= ylim[1]]
    if near:
        ax.plot(*zip(*near), 'o', color='0.6', label='stable', alpha=0.8)
    if inside:
        ax.plot(*zip(*inside), 'x', color='tab:red', label='rings or faults (infeasible)')
    off = (len(unstable) - len(inside), len(stable) - len(near))
    if any(off):
        ax.text(0.02, 0.97, f'off this view: {off[0]} that ring or fault, {off[1]} stable but far worse',
                transform=ax.transAxes, va='top', fontsize=8, color='tab:red')
    front = [point(t) for t in result['front']]
    if front:
        ax.plot(*zip(*sorted(front)), '-o', color='tab:blue', label='Pareto front')
    ax.plot([u[CONSTRAINED]], [u['peak_abs_E_um']], 's', color='black', markersize=9, label='untuned')
    ax.axvline(u[CONSTRAINED] + result['settings']['slack_um'], color='black', lw=0.8, ls='--',
               label='constraint: ss mean |e| of the untuned gains')
    if result['best'] is not None:
        b = result['best']['figures']
        ax.plot([b[CONSTRAINED]], [b['peak_abs_E_um']], '*', color='tab:green', markersize=15, label='best feasible')
    ax.set_xlim(*xlim)
    ax.set_ylim(*ylim)
    ax.set_xlabel('steady-state mean |e|, worst case and axis (um)')
    ax.set_ylabel('peak |E|, worst case and axis (um)')
    ax.set_title(f"pmlsm tune {result['settings']['strategy']}: {len(result['trials'])} candidates")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc='best', framealpha=0.9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path

"""What the ``pmlsm`` commands do, as plain functions (the command line is a thin layer)."""
from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from pmlsm_coordinator.coupling import STRATEGIES
from pmlsm_sim.bench.engine import Engine, RunResult
from pmlsm_sim.bench.params import scenario_with_parameters
from pmlsm_sim.bench.plots import plot_comparison
from pmlsm_sim.bench.results import write_run
from pmlsm_sim.bench.scenario import ScenarioError, builtin_scenarios, load_scenario

COMPARE_CASES = ('paper-noload', 'paper-spring')


def list_scenarios() -> list[tuple[str, str]]:
    """(name, description) of every shipped scenario."""
    out = []
    for name in builtin_scenarios():
        out.append((name, load_scenario(name).description))
    return out


def run_scenario(name: str, out: Path | None = None, seed: int | None = None, axes: int | None = None,
                 duration_s: float | None = None, plots: bool = True, progress: bool = False,
                 params_file: Path | None = None) -> RunResult:
    """Run a scenario in the engine (with the gains of ``params_file`` merged over it, see
    :func:`.params.scenario_with_parameters`); write its outputs to ``out`` if given."""
    overrides = {'seed': seed, 'axes': axes, 'duration_s': duration_s}
    sc = load_scenario(name, overrides)
    if params_file is not None:
        sc = scenario_with_parameters(sc, params_file, overrides)
    result = Engine(sc).run(progress=progress)
    if out is not None:
        write_run(result, out, plots)
    return result


def _fmt(value: float | None) -> str:
    if value is None:
        return 'n/a'
    return f'{value:.1f} um' if value < 100 else f'{value:.0f} um'


def metrics_table(results: dict[str, dict], title: str) -> str:
    """Markdown table shaped like the paper's Tables 2 and 3 (columns M1..MN per run)."""
    labels = list(results)
    n = len(results[labels[0]]['axes'])
    head = '| ' + title + ' | ' + ' | '.join(f'{lab} M{i + 1}' for lab in labels for i in range(n)) + ' |'
    rule = '|---' * (1 + n * len(labels)) + '|'
    rows = []
    for key, text in (('ss_max_abs_e_um', 'tracking error (ss max)'), ('ss_max_abs_E_um', 'synergistic error (ss max)'),
                      ('ss_mean_abs_e_um', 'tracking error (ss mean)'),
                      ('peak_abs_E_um', 'synergistic error (peak, run)'),
                      ('overshoot_um', 'overshoot'), ('settling_ms', 'settling (ms)')):
        cells = []
        for lab in labels:
            for ax in results[lab]['axes']:
                v = ax[key]
                cells.append('n/a' if v is None else (f'{v:.0f}' if key == 'settling_ms' else _fmt(v)))
        rows.append(f'| {text} | ' + ' | '.join(cells) + ' |')
    return '\n'.join([head, rule, *rows])


ENGINES = ('engine', 'ros')


def compare(case: str, strategies: Sequence[str] = STRATEGIES, out: Path | None = None, seed: int | None = None,
            duration_s: float | None = None, progress: bool = False,
            engine: str = 'engine', domain_id: int | None = None) -> tuple[str, dict[str, RunResult]]:
    """Run ``<case>-<strategy>`` for each strategy (in the engine, or through the ROS graph
    with ``engine='ros'``); return the Markdown table and the runs."""
    if case not in COMPARE_CASES:
        raise ScenarioError(f'case = {case!r}; allowed: {", ".join(COMPARE_CASES)}')
    for s in strategies:
        if s not in STRATEGIES:
            raise ScenarioError(f'strategy = {s!r}; allowed: {", ".join(STRATEGIES)}')
    if engine not in ENGINES:
        raise ScenarioError(f'engine = {engine!r}; allowed: {", ".join(ENGINES)}')
    results = {}
    for s in strategies:
        name = f'{case}-{s}'
        if engine == 'ros':
            from pmlsm_sim.commands.launch import launch  # deferred: the graph's launcher, for engine='ros' only
            results[s] = launch(name, (out or Path('runs') / 'compare') / f'{name}-ros', duration_s=duration_s,
                                seed=seed, domain_id=domain_id)
        else:
            results[s] = run_scenario(name, out / name if out else None, seed=seed, duration_s=duration_s,
                                      progress=progress)
    table = metrics_table({s: r.metrics for s, r in results.items()}, case)
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        (out / f'{case}.md').write_text(table + '\n')
        any_result = next(iter(results.values()))
        plot_comparison({s: r.trace for s, r in results.items()}, f'{case}: synergistic errors',
                        out / f'{case}-synergistic.png',
                        resolution_um=any_result.scenario.encoder.resolution_m * 1e6)
    return table, results

"""``pmlsm sweep``: one scenario over random draws of the simulated motors' parameters.

Each draw scales every axis's mover mass, viscous friction and force constant by factors
drawn uniformly from [1 - spread, 1 + spread] (defaults +-30 %, +-50 %, +-10 %), while the
controllers keep their nominal catalogue models: it shows how far the strategies are robust
to model error. A draw counts as *stable* when every axis settles after every move and its
steady-state error stays below ``unstable_um``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pmlsm_msgs_py.core.spec import check_fields, param
from pmlsm_sim.bench.engine import Engine
from pmlsm_sim.bench.errors import ScenarioError
from pmlsm_sim.bench.scenario import load_scenario, scenario_from_dict
from pmlsm_sim.commands.distributed import run_jobs


@dataclass(frozen=True)
class Spread:
    """Relative half-widths of the uniform draws (0.3 = +-30 %)."""

    mass: float = param(0.3, '', 0.0, 0.9, 'relative spread of the mover masses (+-)')
    friction: float = param(0.5, '', 0.0, 0.99, 'relative spread of the viscous frictions (+-)')
    force_constant: float = param(0.1, '', 0.0, 0.9, 'relative spread of the force constants (+-)')

    def __post_init__(self) -> None:
        check_fields(self, 'spread', ScenarioError)


def draws(n_draws: int, n_axes: int, spread: Spread, seed: int) -> np.ndarray:
    """Factors, shape (n_draws, n_axes, 3): mass, friction, force constant."""
    rng = np.random.default_rng(seed)
    half = np.array([spread.mass, spread.friction, spread.force_constant])
    return 1.0 + rng.uniform(-1.0, 1.0, (n_draws, n_axes, 3)) * half


def drawn_scenario(source: dict, duration_s: float, factors: np.ndarray | None = None, seed: int | None = None,
                   sections: dict[str, dict] | None = None):
    """The scenario ``source`` (a scenario file's mapping: the job carries it, so a worker
    on another machine needs no file) run for ``duration_s``, with its simulated motors'
    mass, friction and force constant scaled by ``factors`` (per axis; None: as the file
    has them; its other motor settings stay), the random loads drawn from ``seed`` (None:
    the scenario's), and ``sections`` (``{'coupling': {'kp': 1.0}}``) merged over its own."""
    data = dict(source, duration_s=duration_s)
    if seed is not None:
        data['seed'] = seed
    if factors is not None:
        base = scenario_from_dict(data)
        own = list(source.get('motors') or [{}] * len(base.motors))
        data['motors'] = [{**(own[i] if i < len(own) else {}), 'mass_kg': m.mass_kg * f[0],
                           'viscous_friction_Nspm': m.viscous_friction_Nspm * f[1],
                           'force_constant_NpA': m.force_constant_NpA * f[2]}
                          for i, (m, f) in enumerate(zip(base.motors, factors))]
    for section, values in (sections or {}).items():
        data[section] = {**(data.get(section) or {}), **values}
    return scenario_from_dict(data)


def _worst(values: list) -> float | None:
    """The largest value; None when some axis has none (no steady state to judge)."""
    return None if any(v is None for v in values) else max(values)


def summary(metrics: dict, faults: list, unstable_um: float) -> dict:
    """The worst figures over the axes of one run, and whether it was *stable*: no fault,
    every axis settled after every move and its steady-state max |e| below ``unstable_um``."""
    axes = metrics['axes']
    ss_e = [a['ss_max_abs_e_um'] for a in axes]
    stable = not faults and all(a['settling_ms'] is not None for a in axes) and all(
        v is not None and v < unstable_um for v in ss_e)
    return {'stable': stable, 'faults': len(faults),
            'ss_max_abs_e_um': max((v for v in ss_e if v is not None), default=None),
            'ss_mean_abs_e_um': _worst([a['ss_mean_abs_e_um'] for a in axes]),
            'ss_max_abs_E_um': _worst([a['ss_max_abs_E_um'] for a in axes]),
            'peak_abs_E_um': max(a['peak_abs_E_um'] for a in axes),
            'overshoot_um': max(a['overshoot_um'] for a in axes),
            'settling_ms': max((a['settling_ms'] or float('inf')) for a in axes)}


def _run_one(args: tuple) -> dict:
    source, duration_s, factors, unstable_um = args
    result = Engine(drawn_scenario(source, duration_s, factors)).run()
    return {'factors': factors.tolist(), **summary(result.metrics, result.extra['faults'], unstable_um)}


def sweep(name: str, n_draws: int = 20, spread: Spread = Spread(), seed: int = 0, duration_s: float = 5.0,
          unstable_um: float = 50.0, workers: int | None = None, scheduler: str | None = None,
          progress: bool = True) -> list[dict]:
    """Run ``name`` for every draw (on Dask, :func:`.distributed.run_jobs`); one result row
    per draw, in the draws' order, the same wherever the runs went."""
    base = load_scenario(name)
    jobs = [(base.source, duration_s, f, unstable_um) for f in draws(n_draws, base.axes, spread, seed)]
    return run_jobs(_run_one, jobs, workers=workers, scheduler=scheduler, label=f'sweep {name}', progress=progress)


def _num(value: float | None, digits: int) -> str:
    return 'n/a' if value is None else f'{value:.{digits}f}'


def sweep_table(name: str, rows: list[dict]) -> str:
    """Markdown table of a sweep: one line per draw, then the worst case."""
    lines = [f'| {name} draw | mass x | friction x | k_t x | stable | ss max e (um) | ss max E (um) | '
             'peak E (um) | overshoot (um) | settling (ms) |', '|---' * 10 + '|']
    for i, r in enumerate(rows):
        f = np.array(r['factors'])
        fmt = lambda col: '/'.join(f'{v:.2f}' for v in f[:, col])  # noqa: E731
        lines.append(f"| {i} | {fmt(0)} | {fmt(1)} | {fmt(2)} | {'yes' if r['stable'] else 'NO'} | "
                     f"{_num(r['ss_max_abs_e_um'], 1)} | {_num(r['ss_max_abs_E_um'], 1)} | "
                     f"{_num(r['peak_abs_E_um'], 0)} | "
                     f"{_num(r['overshoot_um'], 1)} | {_num(r['settling_ms'], 0)} |")
    stable = sum(r['stable'] for r in rows)
    lines.append(f'\n{stable} of {len(rows)} draws stable; worst ss max e '
                 f"{max(r['ss_max_abs_e_um'] or 0 for r in rows):.1f} um, worst peak E "
                 f"{max(r['peak_abs_E_um'] or 0 for r in rows):.0f} um")
    return '\n'.join(lines)

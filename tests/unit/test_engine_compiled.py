"""The engine's compiled loop (pmlsm_sim.bench.engine_kernel) against its Python loop.

The oracle is the engine itself with ``compiled=False``: every sample through the pieces'
Python methods, the loop the ROS graph is checked against (tests/integration/test_graph.py).
Every field of the trace, every fault and every counter must be the same bits, over every
built-in scenario and over the rare paths the compiled loop hands back to Python in the
middle of a sample (a following-error fault, a drive trip) or before one (a mass change, a
move to plan, a sample the identifier learns from).
"""
from __future__ import annotations

import dataclasses
import inspect

import numba
import numpy as np
import pytest

from pmlsm_sim.bench import engine_kernel
from pmlsm_sim.bench.engine import Engine
from pmlsm_sim.bench.scenario import builtin_scenarios, load_scenario, scenario_from_dict


def both(sc):
    """(Python-loop result, compiled result, the compiled engine)."""
    python = Engine(sc).run(compiled=False)
    engine = Engine(sc)
    return python, engine.run(), engine


def assert_same_run(python, compiled):
    for name in (f.name for f in dataclasses.fields(python.trace)):
        a, b = getattr(python.trace, name), getattr(compiled.trace, name)
        assert np.array_equal(a, b, equal_nan=True), f'trace.{name} differs first at {np.argwhere(a != b)[:1]}'
    assert python.metrics['faults'] == compiled.metrics['faults']
    assert python.metrics['axes'] == compiled.metrics['axes']
    for key, value in python.extra.items():
        if key != 'compiled_samples':
            assert compiled.extra[key] == value, key


@pytest.mark.parametrize('name', sorted(builtin_scenarios()))
def test_every_builtin_scenario_is_the_same_bits_compiled(name):
    """3 s: the first move, its plateau and the second move (planned with the identified masses).
    A weak drive against its spring keeps one axis moving, so the identifier keeps learning
    and most of those samples stay in Python."""
    python, compiled, engine = both(load_scenario(name, {'duration_s': 3.0}))
    assert_same_run(python, compiled)
    # The compiled loop did take over: most of a square-wave run is plateau.
    share = compiled.extra['compiled_samples'] / len(compiled.trace.t)
    print(f'{name}: {share:.0%} of the samples compiled, stops {dict(engine.compiled_stops)}')
    assert share > (0.15 if name.startswith('weak-drive') else 0.85)   # weak drives: see doc/known-gaps.md


@pytest.mark.parametrize('case, stop', [
    ({'following_error': {'window_m': 5e-6, 'timeout_s': 0.0},
      'loads': {'axis2': [{'kind': 'step', 'time_s': 1.5, 'force_N': 200.0}]}}, 'fault'),
    ({'loads': {'axis2': [{'kind': 'step', 'time_s': 1.5, 'force_N': 1e5}]},       # the overcurrent trip, not
      'drive_limits': {'position_min_m': -1e3, 'position_max_m': 1e3, 'max_velocity_mps': 200.0}}, 'trip'),  # a limit
    ({'loads': {'axis3': [{'kind': 'mass', 'time_s': 1.5, 'mass_kg': 7.0}]}}, 'end'),
    ({'strategy': 'acc', 'sync': {'jerk_time_s': 0.0}, 'reference': {'kind': 'step', 'amplitude_m': 0.01,
                                                                     'time_s': 0.55}}, 'plan'),
])
def test_the_rare_paths_hand_back_to_python_with_the_same_bits(case, stop):
    sc = scenario_from_dict({'name': f'rare-{stop}', 'duration_s': 2.0, **case})
    python, compiled, engine = both(sc)
    assert_same_run(python, compiled)
    assert engine.compiled_stops[stop] >= 1, dict(engine.compiled_stops)
    if 'mass' in str(case):
        assert engine.drives.plant.mass[2] == 7.0          # the payload was picked up in the compiled run
    if stop in ('fault', 'trip'):
        fault = compiled.metrics['faults'][0]
        assert 1500 <= fault['sample'] <= 1504 and fault['code'] == ('following_error' if stop == 'fault'
                                                                    else 'overcurrent')


def test_the_samples_the_identifier_learns_from_run_compiled_with_the_same_bits():
    """Since the identifier's learning is a kernel (take_sample), a run of moves stays in the
    compiled loop: every sample but the planned ones, the same bits as the Python loop, with
    the identifier's updates and estimates as the Python loop had them."""
    sc = scenario_from_dict({'name': 'learning', 'duration_s': 2.0, 'strategy': 'master-slave',
                             'reference': {'kind': 'p2p', 'move_time_s': 0.3}})
    python_engine, engine = Engine(sc), Engine(sc)
    python, compiled = python_engine.run(compiled=False), engine.run()
    assert_same_run(python, compiled)
    assert engine.identifier.updates.min() > 100, engine.identifier.updates
    assert engine.identifier.updates.tolist() == python_engine.identifier.updates.tolist()
    for name in ('theta', 'covariance', 'mass_kg', 'friction_Nspm', 'stiffness_Npm'):
        assert np.array_equal(getattr(engine.identifier.state, name), getattr(python_engine.identifier.state, name),
                              equal_nan=True), name
    share = compiled.extra['compiled_samples'] / len(compiled.trace.t)
    assert share > 0.99, (share, dict(engine.compiled_stops))


def test_a_fault_inside_a_compiled_stretch_is_reported_in_its_own_sample():
    """The fault latches in the sample the compiled loop stopped in, and every axis is held
    from the next one on, as the Python loop does."""
    sc = scenario_from_dict({'name': 'creep', 'duration_s': 2.0,
                             'following_error': {'window_m': 5e-6, 'timeout_s': 0.0},
                             'loads': {'axis2': [{'kind': 'step', 'time_s': 1.5, 'force_N': 200.0}]}})
    result = Engine(sc).run()
    k = result.metrics['faults'][0]['sample']
    assert np.ptp(result.trace.reference[k + 1:]) == 0.0


def _direct_dispatchers(dispatcher) -> set:
    """The numba functions ``dispatcher`` names in its code (its direct callees)."""
    func = dispatcher.py_func
    names = set(func.__code__.co_names)
    for const in func.__code__.co_consts:
        if inspect.iscode(const):
            names |= set(const.co_names)
    found = set()
    for name in names:
        value = func.__globals__.get(name)
        candidates = [getattr(value, attr) for attr in dir(value)] if inspect.ismodule(value) else [value]
        found |= {c for c in candidates if isinstance(c, numba.core.registry.CPUDispatcher) and c is not dispatcher}
    return found


def _called_dispatchers(dispatcher, seen):
    """Every numba function ``dispatcher`` calls, directly or through the ones it calls."""
    func = dispatcher.py_func
    names = set(func.__code__.co_names)
    for const in func.__code__.co_consts:
        if inspect.iscode(const):
            names |= set(const.co_names)
    for name in names:
        value = func.__globals__.get(name)
        if inspect.ismodule(value):
            candidates = [getattr(value, attr) for attr in dir(value)]
        else:
            candidates = [value]
        for c in candidates:
            if isinstance(c, numba.core.registry.CPUDispatcher) and c not in seen:
                seen.add(c)
                _called_dispatchers(c, seen)
    return seen


def test_the_cache_digest_covers_every_file_whose_kernels_the_loop_calls():
    """numba's cache checks only the defining file: the compiled loop's cache is keyed on a
    digest of the files of every kernel it calls, so each of those files must be in it."""
    covered = {inspect.getsourcefile(m) for m in engine_kernel.DIGESTED}
    called = _called_dispatchers(engine_kernel.run_quiet, set())
    files = {inspect.getsourcefile(d.py_func) for d in called}
    assert len(called) >= 10
    assert files - {inspect.getsourcefile(engine_kernel)} <= covered, files - covered
    assert engine_kernel.run_quiet.py_func.__closure__[0].cell_contents == engine_kernel._digest()


def test_every_kernel_the_loop_calls_calls_only_kernels_of_its_own_file():
    """The digest recompiles the loop itself, but a kernel it calls is loaded from that
    kernel's own cache, which numba checks against that kernel's file only: a kernel that
    called one in another file would keep running the callee's old code after a change there
    (the identifier's learn calling rls.py and zoh.py did, until they moved to one kernels
    module)."""
    for kernel in _called_dispatchers(engine_kernel.run_quiet, set()):
        home = inspect.getsourcefile(kernel.py_func)
        foreign = {inspect.getsourcefile(c.py_func) for c in _direct_dispatchers(kernel)} - {home}
        assert not foreign, f'{kernel.py_func.__qualname__} ({home}) calls kernels of {foreign}'

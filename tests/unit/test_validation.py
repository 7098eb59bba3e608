"""Bad input gets one clear line and exit 2; no accepted value crashes a run.

* The field declarations (pmlsm_msgs_py.core.spec) against hand-derived cases.
* A corpus of hand-picked bad files (tests/data/bad_scenarios), each with the error it must give.
* A fuzz test (hypothesis) of scenario files generated from the declarations: a clear error
  naming a field, or a run that finishes with a finite trace, within a time bound.
* Command-line arguments, output directories, parameter files and bags.
* The generated scenario reference is current.
"""
from __future__ import annotations

import dataclasses
import math
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from pmlsm_axis.errors import AxisConfigError
from pmlsm_axis.smc import SmcGains
from pmlsm_coordinator.reference import SPECS as REFERENCE_SPECS
from pmlsm_msgs_py.core.spec import Spec, check_value, param, specs
from pmlsm_sim.commands import cli
from pmlsm_sim.bench import schema
from pmlsm_sim.bench.engine import Engine
from pmlsm_sim.bench.errors import InputError
from pmlsm_sim.bench.params import read_parameter_file
from pmlsm_sim.bench.scenario import LOAD_KINDS, SECTIONS, Scenario, ScenarioError, load_scenario, scenario_from_dict
from pmlsm_sim.bench.yamlfile import parse_yaml, read_yaml

ROOT = Path(__file__).resolve().parents[2]
CORPUS = ROOT / 'tests' / 'data' / 'bad_scenarios'
EXPECTED = yaml.safe_load((CORPUS / 'expected.yaml').read_text())
PMLSM = str(Path(sys.executable).with_name('pmlsm'))


# -- the declarations ----------------------------------------------------------------------

def test_check_value_by_kind_and_bound():
    fraction = Spec('', 0.0, 1.0, open_low=True)
    assert check_value(fraction, float, 'x', 1, ValueError) == 1.0 and isinstance(check_value(
        fraction, float, 'x', 1, ValueError), float)
    for bad, text in ((0.0, r'x = 0\.0 is outside the allowed range \(0, 1\]'), (1.5, 'outside'),
                      (math.nan, 'expected a finite number'), (math.inf, 'expected a finite number'),
                      (True, 'expected a finite number'), ('0.5', 'expected a finite number'), (None, 'finite')):
        with pytest.raises(ValueError, match=text):
            check_value(fraction, float, 'x', bad, ValueError)
    count = Spec('samples', 1, 10)
    assert check_value(count, int, 'n', 3.0, ValueError) == 3                  # from a file: 3.0 is 3
    with pytest.raises(ValueError, match=r'n = 3\.0: expected an integer in \[1, 10\] samples'):
        check_value(count, int, 'n', 3.0, ValueError, strict=True)             # in code: an int
    assert check_value(count, int, 'n', np.int64(4), ValueError) == 4
    with pytest.raises(ValueError, match='expected true or false'):
        check_value(Spec(), bool, 'flag', 1, ValueError)
    with pytest.raises(ValueError, match="k = 'c'; allowed: a, b"):
        check_value(Spec(choices=('a', 'b')), str, 'k', 'c', ValueError)
    pair = Spec('kg', 0.0, 10.0, open_low=True)
    assert check_value(pair, tuple[float, float], 'b', [1, 2], ValueError) == (1.0, 2.0)
    for bad in ([2, 1], [0, 1], [1], [1, math.nan], 'ab'):
        with pytest.raises(ValueError, match='b = '):
            check_value(pair, tuple[float, float], 'b', bad, ValueError)
    per_axis = Spec('rad/s', 0.1, 1e4, per_axis=True)
    assert check_value(per_axis, float, 'w', np.array([1.0, 2.0]), ValueError) is not None
    with pytest.raises(ValueError, match='outside'):
        check_value(per_axis, float, 'w', np.array([1.0, 0.0]), ValueError)


def test_a_declared_dataclass_checks_itself_with_its_own_error():
    with pytest.raises(AxisConfigError, match=r'smc\.damping = 50\.0 is outside the allowed range \[0\.1, 10\]'):
        SmcGains(damping=50.0)
    assert SmcGains(damping=np.array([1.0, 2.0])).damping.shape == (2,)      # per-axis gains

    @dataclasses.dataclass(frozen=True)
    class Probe:
        rate_hz: float = param(5.0, 'Hz', 1.0, 10.0, 'a rate')
    assert specs(Probe)['rate_hz'][0].range_text() == '[1, 10] Hz'


def _every_declared_class() -> dict[str, type]:
    return {**SECTIONS, **{f'loads.{k}': v for k, v in LOAD_KINDS.items()}, 'scenario': Scenario}


@pytest.mark.parametrize('where', sorted(_every_declared_class()))
def test_every_bounded_field_refuses_values_beyond_its_bounds(where):
    """For each declared number: the default is inside, and just outside either bound is
    refused by the scenario validation, naming the field (the validation reads the same
    declaration, so this checks that every field is wired to it)."""
    cls = _every_declared_class()[where]
    for name, (spec, kind) in specs(cls).items():
        if kind not in (int, float) or where == 'scenario' and name in ('axes',):
            continue
        for bad in ([spec.low - max(1.0, abs(spec.low))] if spec.low is not None else []) + \
                   ([spec.high + max(1.0, abs(spec.high))] if spec.high is not None else []) + \
                   ([spec.low] if spec.open_low else []):
            data = _minimal()
            if where == 'scenario':
                data[name] = bad
                path = name
            elif where.startswith('loads.'):
                kind_name = where.split('.')[1]
                item = {'kind': kind_name, **_required_load_fields(kind_name), name: bad}
                data['loads'] = {'all': [item]}
                path = f'loads.all[0].{name}'
            else:
                data[where] = {name: bad}
                path = f'{where}.{name}'
            with pytest.raises(ScenarioError, match=re.escape(path)):
                scenario_from_dict(data)


def _minimal() -> dict:
    return {'name': 'fuzz', 'duration_s': 0.05}


def _required_load_fields(kind: str) -> dict:
    return {'spring': {'stiffness_Npm': 100.0}, 'random': {}, 'step': {'time_s': 0.0, 'force_N': 1.0},
            'mass': {'time_s': 0.0, 'mass_kg': 5.0}}[kind]


# -- YAML files ------------------------------------------------------------------------------

def test_yaml_reads_yaml_1_2_floats_and_refuses_duplicates_depth_and_aliases():
    assert parse_yaml('a: 1e6\nb: -2.5E-3\nc: 1.0e+2\nd: 7\ne: "1e6"', 't') == \
        {'a': 1e6, 'b': -2.5e-3, 'c': 100.0, 'd': 7, 'e': '1e6'}
    with pytest.raises(InputError, match="t: duplicate key 'a' at line 2"):
        parse_yaml('a: 1\na: 2\n', 't')
    with pytest.raises(InputError, match='nested too deeply'):
        parse_yaml('a: ' + '[' * 40 + ']' * 40, 't')
    with pytest.raises(InputError, match='nested too deeply'):
        parse_yaml('a: ' + '[' * 5000 + ']' * 5000, 't')                  # the parser's own recursion
    assert parse_yaml('a: &x [1, 2]\nb: *x\n', 't') == {'a': [1, 2], 'b': [1, 2]}   # an alias is fine


def test_read_yaml_names_the_file_level_fault(tmp_path):
    big = tmp_path / 'big.yaml'
    big.write_text('a: ' + 'x' * (2 << 20))
    with pytest.raises(InputError, match=f'scenario {big}: .* too large'):
        read_yaml(big, 'scenario')
    latin = tmp_path / 'latin.yaml'
    latin.write_bytes('name: caf\xe9\n'.encode('latin-1'))
    with pytest.raises(InputError, match=r'not UTF-8 text \(byte 9 is 0xe9\)'):
        read_yaml(latin, 'scenario')
    with pytest.raises(InputError, match='not a regular file'):         # a directory
        read_yaml(tmp_path, 'scenario')
    with pytest.raises(InputError, match='cannot be read'):
        read_yaml(tmp_path / 'missing.yaml', 'scenario')


# -- the corpus ------------------------------------------------------------------------------

def test_the_corpus_lists_every_file():
    assert {p.name for p in CORPUS.glob('*.yaml')} - {'expected.yaml'} == set(EXPECTED)


@pytest.mark.parametrize('name', sorted(EXPECTED))
def test_bad_scenario_gives_its_error(name, tmp_path, capsys):
    out = tmp_path / 'out'
    rc = cli.main(['run', str(CORPUS / name), '--out', str(out), '--no-plots'])
    err = capsys.readouterr().err.strip()
    assert rc == 2, err
    assert len(err.splitlines()) == 1 and 'Traceback' not in err, err
    assert err.startswith(f'pmlsm run: error: scenario {CORPUS / name}: '), err
    assert re.search(EXPECTED[name], err), err
    assert not out.exists()                       # refused before anything was written


@pytest.mark.parametrize('name', ['binary.yaml', 'deep.yaml', 'step_force_huge.yaml'])
def test_bad_scenario_through_the_installed_command(name, tmp_path):
    done = subprocess.run([PMLSM, 'run', str(CORPUS / name), '--out', str(tmp_path / 'o')], capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 2 and 'Traceback' not in done.stderr, done.stderr
    assert re.search(EXPECTED[name], done.stderr) and len(done.stderr.strip().splitlines()) == 1


# -- fuzz ------------------------------------------------------------------------------------

def _values(spec: Spec, kind: object, valid: bool = False) -> st.SearchStrategy:
    """Values for a declared field: mostly inside its range (the bounds themselves often),
    else just outside, else of the wrong type; with ``valid`` only inside."""
    wrong = st.one_of(st.text(max_size=4), st.lists(st.integers(), max_size=2), st.none(),
                      st.dictionaries(st.text(max_size=2), st.integers(), max_size=1),
                      st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308, 1e-320]))
    if kind is bool:
        return st.booleans() if valid else st.one_of(st.booleans(), st.booleans(), st.booleans(), wrong)
    if kind is str:
        good = st.sampled_from(spec.choices or ('x',))
        return good if valid else st.one_of(good, good, good, wrong)
    low = -1e6 if spec.low is None else spec.low
    high = 1e6 if spec.high is None else spec.high
    if kind is int:
        inside = st.integers(int(math.ceil(low)), int(math.floor(min(high, 2**40))))
    elif typing_tuple(kind):
        inside = st.tuples(st.floats(low, high, exclude_min=spec.open_low),
                           st.floats(low, high, exclude_min=spec.open_low)).map(lambda p: sorted(p))
    else:
        edges = [high] if spec.open_low else [low, high]
        inside = st.one_of(st.floats(low, high, allow_nan=False, exclude_min=spec.open_low), st.sampled_from(edges))
    if valid:
        return inside
    outside = st.sampled_from([low - 1.0 - abs(low), high + 1.0 + abs(high), low * 10 - 1, high * 10 + 1])
    return st.one_of(inside, inside, inside, inside, inside, inside, outside, wrong)   # mostly accepted


def typing_tuple(kind: object) -> bool:
    import typing
    return typing.get_origin(kind) is tuple


@st.composite
def scenarios(draw: st.DrawFn, valid: bool = False) -> tuple[dict, list[str]]:
    """A scenario mapping with a few fields drawn from the declarations; the paths it set."""
    data, paths = {'name': 'fuzz'}, []
    for name, (spec, kind) in specs(Scenario).items():
        if name != 'name' and draw(st.integers(0, 5)) == 0:
            data[name] = draw(_values(spec, kind, valid))
            paths.append(name)
    for section in draw(st.lists(st.sampled_from(sorted(SECTIONS) + ['identification']), max_size=3, unique=True)):
        cls = SECTIONS.get(section) or __import__('pmlsm_identification.identifier',
                                                  fromlist=['IdentifierConfig']).IdentifierConfig
        fields = {k: v for k, v in specs(cls).items() if not (section == 'identification' and k == 'sample_time_s')}
        chosen = draw(st.lists(st.sampled_from(sorted(fields)), min_size=1, max_size=3, unique=True))
        data[section] = {k: draw(_values(*fields[k], valid)) for k in chosen}
        paths += [f'{section}.{k}' for k in chosen] + [section]
    if draw(st.booleans()):
        kind = draw(st.sampled_from(sorted(LOAD_KINDS)))
        fields = specs(LOAD_KINDS[kind])
        item = {'kind': kind, **_required_load_fields(kind)}
        for k in draw(st.lists(st.sampled_from(sorted(fields)), max_size=2, unique=True)):
            item[k] = draw(_values(*fields[k], valid))
        data['loads'] = {draw(st.sampled_from(['all', 'axis1', 'axis2'])): [item]}
        paths.append('loads.')
    if draw(st.booleans()):
        kind = draw(st.sampled_from(sorted(REFERENCE_SPECS)))
        ref = {'kind': kind}
        for k in draw(st.lists(st.sampled_from(sorted(REFERENCE_SPECS[kind])), max_size=2, unique=True)):
            ref[k] = draw(_values(REFERENCE_SPECS[kind][k], float, valid))
        data['reference'] = ref
        paths.append('reference')
    return data, paths


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scenarios())
def test_fuzzed_scenario_is_refused_clearly_or_runs_sanely(case):
    _refused_clearly_or_runs_sanely(*case)


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scenarios(valid=True))
def test_fuzzed_in_range_scenario_runs_sanely_or_names_a_rule_across_fields(case):
    """Every value inside its declared range: a run that finishes with a finite trace (a
    drive trip or an axis fault is a sane end), or a refusal by a rule that ties fields
    together (a p2p move longer than half a period, crossed limits, nested time-outs)."""
    _refused_clearly_or_runs_sanely(*case)


def _refused_clearly_or_runs_sanely(data: dict, paths: list[str]) -> None:
    text = yaml.safe_dump(data)                    # through the file reader, as a user's file
    start = time.monotonic()
    try:
        sc = scenario_from_dict(parse_yaml(text, 'fuzz.yaml', ScenarioError))
    except ScenarioError as exc:
        event('refused')
        message = str(exc)
        assert '\n' not in message and any(p in message for p in paths + ['current_loop.rate_hz']), message
        return
    # Accepted: a short run with every accepted value must finish sanely.
    sc.duration_s, sc.axes = min(sc.duration_s, 0.05), sc.axes
    if sc.axes > 4:
        return                                    # (the axes count is covered by the engine's own tests)
    result = Engine(sc).run()
    event('ran' + (' with a fault' if result.extra['faults'] else ''))
    assert np.all(np.isfinite(result.trace.position)), result.extra['faults']
    assert np.all(np.isfinite(result.trace.true_position)), result.extra['faults']
    assert time.monotonic() - start < 60.0


# -- command line, output directories, parameter files -----------------------------------------

@pytest.mark.parametrize('argv, text', [
    (['run', 'paper-noload-vgacc', '--seed', '-1'],
     r'argument --seed: -1 is outside the allowed range \[0, 4294967295\]'),
    (['run', 'paper-noload-vgacc', '--duration', 'abc'],
     r"argument --duration: 'abc' is not a number; allowed: \[0\.01, 86400\] s"),
    (['run', 'paper-noload-vgacc', '--axes', '1'], r'argument --axes: 1 is outside the allowed range \[2, 1000\]'),
    (['launch', 'paper-noload-vgacc', '--domain-id', '-1'],
     r'argument --domain-id: -1 is outside the allowed range \[0, 101\]'),
    (['launch', 'paper-noload-vgacc', '--domain-id', '300'], r'--domain-id: 300 is outside .* ephemeral port range'),
    (['sweep', 'paper-noload-vgacc', '--mass', '2'], r'argument --mass: 2\.0 is outside the allowed range \[0, 0\.9\]'),
    (['accuracy', '--seeds', '0'], r'argument --seeds: 0 is outside the allowed range \[1, 1000\]'),
    (['faults', '--only', 'nope'], r'--only nope: no such case; cases: watchdog'),
    (['run', 'no-such-scenario'], r"scenario 'no-such-scenario': no such file or shipped scenario"),
    # issue 27's flags and files: each one line, exit 2 (before: unbounded reads, tracebacks, internal errors)
    (['launch', 'paper-noload-vgacc', '--params-file', '/dev/zero'],
     r'parameter file /dev/zero: not a regular file; a parameter file is a YAML text file'),
    (['run', '/dev/zero'], r"scenario '/dev/zero': not a regular file"),
    (['view', '--rate', '1e-320'], r'--rate 1e-320: 0 \(every message\) or 0\.001-1e\+06 messages per topic'),
    (['launch', 'paper-noload-vgacc', '--composed', '--view', '--view-rate', '1e-320'],
     r'--view-rate 1e-320: 0 \(every message\) or 0\.001-1e\+06'),
    (['launch', 'paper-noload-vgacc', '--view-rate', '3'], r'--view-rate needs --view'),
    (['reset', '--wait-s', '0'], r'--wait-s: 0\.0 is outside the allowed range \[0\.1, 60\] s'),
    (['reset', '--settle-s', 'soon'], r"--settle-s: 'soon' is not a number; allowed: \[0\.1, 60\] s"),
    (['view', '--write-layout', '/proc/pmlsm-x'], r'--write-layout /proc/pmlsm-x: cannot write it'),
    (['view', '--write-layout', '/dev/null'], r'--write-layout /dev/null: cannot write it: not a regular file'),
    (['topic', 'list', '--ros-args', '--bogus-flag'], r'--ros-args --bogus-flag: refused by rclpy'),
    # a type given is checked before the topic is waited for (it waited 10 s, then exit 1)
    (['topic', 'echo', '/pmlsm/drive/state', 'os/path/join'], r"message type name not understood: 'os/path/join'"),
    (['topic', 'hz', '/pmlsm/drive/state', 'sensor_msgs/msg/Nope'], r'sensor_msgs/msg/Nope is not installed'),
])
def test_bad_arguments_exit_2_with_one_line(argv, text, capsys):
    with pytest.raises(SystemExit) as stop:
        rc = cli.main(argv)
        raise SystemExit(rc)
    err = capsys.readouterr().err.strip()
    assert stop.value.code == 2 and len(err.splitlines()) == 1 and re.search(text, err), err


def test_a_fifo_named_like_a_bag_is_refused_without_opening_it(tmp_path, capsys):
    """Opening a FIFO blocks until a writer comes: ``report`` hung on one (issue 27)."""
    bag = tmp_path / 'bag'
    bag.mkdir()
    fifo = bag / 'x.mcap'
    os.mkfifo(fifo)
    for path in (fifo, bag):              # the file itself, and the bag directory that holds it
        rc = cli.main(['report', str(path)])
        err = capsys.readouterr().err.strip()
        assert rc == 1 and err == f'pmlsm report: {fifo}: not a regular file, not an MCAP recording', err


def test_a_layout_is_not_written_into_a_fifo(tmp_path, capsys):
    """``pmlsm view --write-layout`` on a FIFO waited for a reader for good (issue 27)."""
    fifo = tmp_path / 'layout.json'
    os.mkfifo(fifo)
    rc = cli.main(['view', '--write-layout', str(fifo)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and err == (f'pmlsm view: --write-layout {fifo}: cannot write it: not a regular file; a layout '
                               'is a JSON text file'), err


def test_a_message_type_that_is_not_one_is_refused_by_name():
    """``pmlsm topic echo T os/path/join`` imported any attribute and used it as a type."""
    from pmlsm_msgs_py.recording.types import RecorderError, message_class
    assert message_class('sensor_msgs/msg/JointState').__name__ == 'JointState'
    assert message_class('std_msgs/String').__name__ == 'String'
    for name in ('os/path/join', 'pkg/srv/X', 'a/msg/lower', 'os/msg/Path', 'builtins/msg/Exception'):
        with pytest.raises(RecorderError, match=re.escape(name)):
            message_class(name)


def test_output_directory_faults_are_named(tmp_path, capsys):
    afile = tmp_path / 'afile'
    afile.write_text('x')
    for out, text in ((afile, 'exists and is not a directory'), (afile / 'sub', 'cannot create the directory'),
                      (Path('/dev/null'), 'exists and is not a directory'),
                      (Path('/proc/pmlsm-x'), 'cannot create the directory')):
        rc = cli.main(['run', 'paper-noload-vgacc', '--duration', '0.05', '--no-plots', '--out', str(out)])
        err = capsys.readouterr().err.strip()
        assert rc == 2 and f'--out {out}: {text}' in err and len(err.splitlines()) == 1, err


def test_output_directory_is_created_with_parents_and_defaults_to_the_scenario_name(tmp_path, capsys,
                                                                                    monkeypatch):
    deep = tmp_path / 'a' / 'b' / 'c'
    assert cli.main(['run', 'paper-noload-vgacc', '--duration', '0.05', '--no-plots', '--out', str(deep)]) == 0
    assert (deep / 'metrics.json').is_file()
    scenario = tmp_path / 'elsewhere' / 'my-case.yaml'
    scenario.parent.mkdir()
    scenario.write_text('name: my-experiment\nduration_s: 0.05\n')
    monkeypatch.chdir(tmp_path)
    assert cli.main(['run', str(scenario), '--no-plots']) == 0
    assert (tmp_path / 'runs' / 'my-experiment' / 'metrics.json').is_file()
    capsys.readouterr()


def test_parameter_file_is_checked_before_anything_starts(tmp_path):
    cases = {'binary': (b'\x8f\x00\xff', r'not UTF-8 text'),
             'range': (b'axis2:\n  ros__parameters:\n    smc: {damping: 50.0}\n',
                       r'axis2\.smc\.damping = 50\.0 is outside the allowed range \[0\.1, 10\]'),
             'unknown': (b'coordinator:\n  ros__parameters:\n    coupling: {kpp: 1.0}\n',
                         r'coordinator\.coupling\.kpp: unknown parameter; allowed: kp, ki'),
             'type': (b'sim:\n  ros__parameters:\n    watchdog_samples: five\n',
                      r"sim\.watchdog_samples = 'five': expected an integer"),
             'duplicate': (b'sim:\n  ros__parameters:\n    mode: a\n    mode: b\n', r"duplicate key 'mode'"),
             'shape': (b'sim: 3\n', r'sim: expected \{ros__parameters'),
             # issue 27: what the launcher sets for every node alike
             'run_id': (b"axis1:\n  ros__parameters:\n    run_id: r000000000000\n",
                        r'axis1\.run_id: set by pmlsm launch for every node alike \(a new id per run\)'),
             'axes': (b'identifier:\n  ros__parameters:\n    axes: [axis3, axis2, axis1]\n',
                      r"identifier\.axes: set by pmlsm launch .*the scenario's axes"),
             'mode': (b'coordinator:\n  ros__parameters:\n    mode: realtime\n', r'coordinator\.mode: .*--mode'),
             'output_dir': (b'sim:\n  ros__parameters:\n    output_dir: /tmp/elsewhere\n', r'sim\.output_dir: .*--out'),
             'sample_time_s': (b'axis2:\n  ros__parameters:\n    sample_time_s: 0.002\n',
                               r"axis2\.sample_time_s: .*the scenario's sample_time_s"),
             'use_sim_time': (b'identifier:\n  ros__parameters:\n    use_sim_time: true\n',
                              r'identifier\.use_sim_time: .*--mode'),
             'run_samples': (b'coordinator:\n  ros__parameters:\n    run_samples: 10\n',
                             r"coordinator\.run_samples: .*the scenario's duration_s / sample_time_s"),
             'axis': (b'axis1:\n  ros__parameters:\n    axis: axis2\n', r"axis1\.axis: .*the axis node's name"),
             'identification_period': (b'identifier:\n  ros__parameters:\n    identification: {sample_time_s: 0.002}\n',
                                       r"identifier\.identification\.sample_time_s: set by pmlsm launch .*"
                                       r"the scenario's sample_time_s")}
    for name, (content, text) in cases.items():
        path = tmp_path / f'{name}.yaml'
        path.write_bytes(content)
        with pytest.raises(InputError, match=f'parameter file {re.escape(str(path))}: .*{text}'):
            read_parameter_file(path)
    good = tmp_path / 'good.yaml'
    good.write_text('axis1:\n  ros__parameters:\n    smc: {damping: 1.2}\n    profile_callbacks: true\n')
    assert read_parameter_file(good)['axis1']['ros__parameters']['smc'] == {'damping': 1.2}


def test_launch_refuses_a_bad_parameter_file_without_starting_a_node(tmp_path):
    params = tmp_path / 'p.yaml'
    params.write_bytes(b'\x89\x00binary')
    start = time.monotonic()
    done = subprocess.run([PMLSM, 'launch', 'paper-noload-vgacc', '--duration', '0.2', '--out', str(tmp_path / 'run'),
                           '--params-file', str(params)], capture_output=True, text=True, timeout=60,
                          env=dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST'))
    assert done.returncode == 2 and 'Traceback' not in done.stderr, done.stderr
    assert f'parameter file {params}: not UTF-8 text' in done.stderr
    assert not (tmp_path / 'run' / 'logs').exists() and time.monotonic() - start < 30


# -- the reference -----------------------------------------------------------------------------

def test_the_scenario_reference_is_current():
    """doc/scenario-reference.md is what the declarations generate (regenerate:
    python -m pmlsm_sim.bench.schema > doc/scenario-reference.md)."""
    assert (ROOT / 'doc' / 'scenario-reference.md').read_text() == schema.render()


# -- bags --------------------------------------------------------------------------------------

def _bag(tmp_path: Path) -> Path:
    from pmlsm_msgs_py.recording.bag import BagWriter
    string = b'\x00\x01\x00\x00' + (3).to_bytes(4, 'little') + b'hi\x00'      # CDR of std_msgs/String 'hi'
    with BagWriter(tmp_path / 'bag', chunk_size=64) as writer:
        writer.add_topic('/t', 'std_msgs/msg/String')
        for i in range(20):
            writer.write('/t', string, 1_000_000 * (i + 1))
    return next((tmp_path / 'bag').glob('*.mcap'))


def test_report_and_recover_say_what_is_wrong_with_a_file_that_is_not_a_bag(tmp_path, capsys):
    mcap = _bag(tmp_path)
    size = mcap.stat().st_size
    cases = {'empty': (b'', 'empty file (0 bytes), not an MCAP recording'),
             'random': (bytes(range(256)) * 4, 'not an MCAP file (it does not start with the MCAP magic bytes)'),
             'truncated': (mcap.read_bytes()[:size // 2], f'truncated at byte {size // 2} (no MCAP footer')}
    for name, (content, text) in cases.items():
        path = tmp_path / name / 'run.mcap'
        path.parent.mkdir()
        path.write_bytes(content)
        rc = cli.main(['report', str(path.parent), '--scenario', 'paper-noload-vgacc'])
        err = capsys.readouterr().err.strip()
        assert rc == 1 and text in err and str(path) in err and len(err.splitlines()) == 1, err
        if name == 'truncated':
            assert 'try `pmlsm recover' in err
            continue
        rc = cli.main(['recover', str(path.parent), '--out', str(tmp_path / f'{name}-recovered')])
        err = capsys.readouterr().err.strip()
        assert rc == 1 and text in err and len(err.splitlines()) == 1, err
        assert not (tmp_path / f'{name}-recovered').exists()                # no empty bag written


def test_recover_keeps_what_a_truncated_bag_holds(tmp_path, capsys):
    mcap = _bag(tmp_path)
    counts = []
    for percent in (30, 60, 100):
        cut = tmp_path / f'cut{percent}'
        cut.mkdir()
        (cut / 'run.mcap').write_bytes(mcap.read_bytes()[:mcap.stat().st_size * percent // 100])
        assert cli.main(['recover', str(cut), '--out', str(tmp_path / f'fixed{percent}')]) == 0
        counts.append(int(capsys.readouterr().out.split('/t: ')[1].split()[0]))
    assert 0 < counts[0] < counts[1] <= counts[2] == 20, counts


# -- what an adversarial review found (each was a traceback, a hang or a wrong value) ----------

def test_yaml_1_2_scalars_and_merge_keys():
    data = parse_yaml('a: on\nb: yes\nc: 1:30\nd: 1_0\ne: 0o17\nf: 0x1F\ng: 2.\nh: 2020-01-01\n'
                      'base: &b {k: 1, m: 1}\nmerged: {<<: *b, m: 2}\n', 't')
    assert data == {'a': 'on', 'b': 'yes', 'c': '1:30', 'd': '1_0', 'e': 15, 'f': 31, 'g': 2.0, 'h': '2020-01-01',
                    'base': {'k': 1, 'm': 1}, 'merged': {'k': 1, 'm': 2}}
    with pytest.raises(InputError, match='refers to a value that contains it'):
        parse_yaml('smc: &s {x: *s}\n', 't')


def test_accepted_edge_values_run(tmp_path, capsys):
    # The observer's lag added to the quick stop's delay passed the delay's own 1 s bound.
    for extra in ({'observer': {'bandwidth_radps': 1.0}}, {'quick_stop': {'measurement_delay_s': 1.0}}):
        Engine(scenario_from_dict({'name': 'edge', 'duration_s': 0.05, **extra})).run()
    # A name matplotlib would read as TeX, and a sweep too short for steady-state figures.
    scenario = tmp_path / 'tex.yaml'
    scenario.write_text('name: "a_$x_$"\nduration_s: 0.1\n')
    assert cli.main(['run', str(scenario), '--out', str(tmp_path / 'tex')]) == 0
    assert (tmp_path / 'tex' / 'tracking.png').is_file()
    assert cli.main(['sweep', 'paper-spring-vgacc', '--draws', '1', '--duration', '0.2']) in (0, 1)
    out = capsys.readouterr()
    assert 'internal error' not in out.err and '| n/a |' in out.out


def test_long_paths_and_magic_only_bags_are_refused(tmp_path, capsys):
    long = tmp_path / ('x' * 300)
    assert cli.main(['run', 'paper-noload-vgacc', '--duration', '0.05', '--no-plots', '--out', str(long)]) == 2
    assert cli.main(['run', str(long) + '.yaml']) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all('File name too long' in line for line in err), err
    bag = tmp_path / 'magic'
    bag.mkdir()
    (bag / 'run.mcap').write_bytes(b'\x89MCAP0\r\n')
    assert cli.main(['recover', str(bag), '--out', str(tmp_path / 'fixed')]) == 1
    assert 'nothing to recover' in capsys.readouterr().err and not (tmp_path / 'fixed').exists()


def test_parameter_file_integers_for_floats_unknown_nodes_and_rules_across_fields(tmp_path):
    from pmlsm_sim.bench.params import check_merged_parameters
    path = tmp_path / 'p.yaml'
    path.write_text('axis1:\n  ros__parameters:\n    smc: {damping: 2}\n    lockstep_timeout_s: 3\n')
    data = read_parameter_file(path, ['sim', 'axis1'])
    assert data['axis1']['ros__parameters']['smc']['damping'] == 2.0
    assert isinstance(data['axis1']['ros__parameters']['smc']['damping'], float)
    with pytest.raises(InputError, match="'axis9': no such node in this graph; nodes: sim, axis1"):
        path.write_text('axis9:\n  ros__parameters: {}\n')
        read_parameter_file(path, ['sim', 'axis1'])
    with pytest.raises(InputError, match=r'axis1\.reference\.amplitude_m = nan: expected a finite number'):
        path.write_text('axis1:\n  ros__parameters:\n    reference: {amplitude_m: .nan}\n')
        read_parameter_file(path, ['axis1'])
    merged = {'coordinator': {'ros__parameters': {'fuzzy': {'gain_min': 3.0, 'gain_max': 1.0}}}}
    with pytest.raises(InputError, match=r'p\.yaml: coordinator\.fuzzy: fuzzy\.gain_min = 3\.0'):
        check_merged_parameters(merged, str(path))
    # an axis's soft limits obey the scenario's rule (pmlsm launch checks them with its scenario)
    sc = load_scenario('paper-noload-vgacc')
    outside = {'axis1': {'ros__parameters': {'soft_limits': {'min_m': 0.1, 'max_m': 0.45}}}}
    check_merged_parameters(outside, str(path))                 # without a scenario: within the group only
    with pytest.raises(InputError, match=r"p\.yaml: axis1\.soft_limits: \[0\.1, 0\.45\] m must contain the "
                                         r"movers' start position 0 m"):
        check_merged_parameters(outside, str(path), sc)
    beyond = {'axis2': {'ros__parameters': {'soft_limits': {'min_m': -0.59}}}}
    with pytest.raises(InputError, match=r"p\.yaml: axis2\.soft_limits: \[-0\.59, 0\.5\] m must lie within the "
                                         r"drives' position limits"):
        check_merged_parameters(beyond, str(path), sc)
    check_merged_parameters({'axis1': {'ros__parameters': {'soft_limits': {'min_m': -0.3}}}}, str(path), sc)


def test_json_documents_hold_no_infinity():
    assert cli._finite({'a': [1.0, math.inf, {'b': -math.inf, 'c': math.nan}], 'd': 'x'}) == \
        {'a': [1.0, None, {'b': None, 'c': None}], 'd': 'x'}


def test_sample_gaps_are_runs_of_missing_samples():
    from pmlsm_sim.bench.report import gap_text, sample_gaps
    mask = np.ones(20, dtype=bool)
    mask[[3, 4, 5, 9, 19]] = False
    assert sample_gaps(mask) == [(3, 5), (9, 9), (19, 19)]
    assert sample_gaps(np.ones(4, dtype=bool)) == [] and sample_gaps(np.zeros(3, dtype=bool)) == [(0, 2)]
    assert gap_text([(3, 5), (9, 9)]) == '3-5, 9'
    assert gap_text([(i, i) for i in range(7)]) == '0, 1, 2, 3, 4 and 2 more'

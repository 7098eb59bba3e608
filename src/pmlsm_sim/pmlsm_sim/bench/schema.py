"""The scenario reference (``doc/scenario-reference.md``), generated from the declarations.

Every range in it is the one the validation applies, because both read the same
:func:`pmlsm_msgs_py.core.spec.param` declarations. Regenerate it after changing one::

    python -m pmlsm_sim.bench.schema > doc/scenario-reference.md

(``tests/unit/test_validation.py`` fails while the file is stale.)
"""
from __future__ import annotations

import inspect
import sys

from pmlsm_coordinator.reference import REFERENCE_KINDS, SPECS as REFERENCE_SPECS
from pmlsm_identification.identifier import IdentifierConfig
from pmlsm_msgs_py.core.spec import Spec, reference_rows
from pmlsm_sim.bench.scenario import LOAD_KINDS, MAX_TRACE_GIB, SECTIONS, TRACE_BYTES_PER_AXIS_SAMPLE, Scenario
from pmlsm_sim.bench.yamlfile import MAX_BYTES, MAX_DEPTH, MAX_NODES
from pmlsm_sim.motors import MotorParams

_HEAD = f"""# Scenario reference

Generated from the field declarations (`pmlsm_msgs_py.core.spec.param`) by
`python -m pmlsm_sim.bench.schema > doc/scenario-reference.md`; the validation of
`pmlsm run`, `pmlsm launch` and the nodes' parameters reads the same declarations.
Units are SI. A scenario file is a YAML mapping; every field but `name` is optional.

A value outside its range, of the wrong type, or an unknown field stops the command before
anything runs, with one line naming the file, the field and what is allowed, and exit
status 2. The file itself is refused when it is not UTF-8 text, larger than {MAX_BYTES} bytes,
nested deeper than {MAX_DEPTH} levels, expands through aliases to more than {MAX_NODES} values,
or repeats a key. Plain values are read by YAML 1.2's core schema: `1e6` and `1.0e-3` are
numbers, `on`, `yes`, `1:30` and `1_0` are text (YAML 1.1 read them as true, true, 90 and
10); merge keys (`<<: *anchor`) work; an alias that refers to a value containing it is
refused. `.inf` and `.nan` are refused everywhere. A run whose traces would need more than
{MAX_TRACE_GIB:g} GiB (samples x axes above {int(MAX_TRACE_GIB * 2**30 / TRACE_BYTES_PER_AXIS_SAMPLE)}) is
refused before it starts.
"""


def _table(rows: list[tuple[str, str, str, str]], prefix: str = '') -> list[str]:
    out = ['| field | default | allowed | meaning |', '|---|---|---|---|']
    for name, default, allowed, description in rows:
        out.append(f'| `{prefix}{name}` | {default} | {allowed} | {description} |')
    return out


def _spec_rows(fields: dict[str, Spec]) -> list[tuple[str, str, str, str]]:
    return [(name, '', spec.range_text(), spec.description) for name, spec in fields.items()]


def _defaults(cls: type) -> dict[str, str]:
    return {k: f'{v.default:g}' for k, v in inspect.signature(cls).parameters.items()
            if v.default is not inspect.Parameter.empty}


def render() -> str:
    """The whole reference as Markdown."""
    lines = [_HEAD, '## Top level', '']
    lines += _table(reference_rows(Scenario))
    lines += ['', 'Sections: `motors`, `reference`, `loads` and the configuration sections below.', '',
              '## motors', '',
              'A list of at most `axes` mappings; entry i changes the *simulated* motor of axis i+1 (the '
              "controllers keep the bench's catalogue models). Defaults are the catalogue motor's.", '']
    lines += _table([(r[0], 'catalogue' if r[1] == '(required)' else r[1], *r[2:])
                     for r in reference_rows(MotorParams) if r[0] != 'name'], 'motors[i].')
    lines += ['', '## reference', '', '`kind`: one of ' + ', '.join(REFERENCE_SPECS) + ' (default square).', '']
    for kind, fields in REFERENCE_SPECS.items():
        lines += [f'### reference, kind: {kind}', '']
        defaults = _defaults(REFERENCE_KINDS[kind])
        lines += _table([(n, defaults.get(n, ''), *rest) for n, _, *rest in _spec_rows(fields)], 'reference.')
        lines.append('')
    lines += ['## loads', '',
              'A mapping of axis name (`axis1`, ...) or `all` to a list of loads, each with a `kind`: '
              + ', '.join(LOAD_KINDS) + '.', '']
    for kind, cls in LOAD_KINDS.items():
        lines += [f'### loads, kind: {kind}', '']
        lines += _table(reference_rows(cls))
        lines.append('')
    lines += ['## identification', '']
    lines += _table([r for r in reference_rows(IdentifierConfig) if r[0] != 'sample_time_s'], 'identification.')
    lines += ['', '`identification.sample_time_s` is the scenario\'s `sample_time_s`.', '']
    for key, cls in SECTIONS.items():
        lines += [f'## {key}', '']
        lines += _table(reference_rows(cls), f'{key}.')
        lines.append('')
    return '\n'.join(lines).rstrip() + '\n'


if __name__ == '__main__':
    sys.stdout.write(render())

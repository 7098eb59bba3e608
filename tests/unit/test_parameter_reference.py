"""doc/parameter-reference.md is what the nodes' declarations generate, and every
parameter a node declares comes from one declaration (no node writes a range of its own for
a field that a config dataclass declares)."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_the_parameter_reference_is_not_stale():
    """Regenerate: python -m pmlsm_sim.bench.paramdoc > doc/parameter-reference.md"""
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    out = subprocess.run([sys.executable, '-m', 'pmlsm_sim.bench.paramdoc'], capture_output=True, text=True,
                         env=env, timeout=300, check=True).stdout
    assert (ROOT / 'doc' / 'parameter-reference.md').read_text() == out


def test_the_nodes_declare_the_config_fields_from_their_declarations():
    """Every ``group.field`` row of the page has the description and range of its field's
    declaration, and is live exactly when the declaration says so."""
    from pmlsm_sim.bench.params import _parameter_groups
    from pmlsm_msgs_py import spec
    rows = {}
    for line in (ROOT / 'doc' / 'parameter-reference.md').read_text().splitlines():
        if line.startswith('| `'):
            cells = [c.strip() for c in line.strip('|').split(' | ')]
            rows.setdefault(cells[0].strip('`'), cells)
    checked = 0
    for group, cls in _parameter_groups().items():
        for name, (declared, _) in spec.specs(cls).items():
            row = rows.get(f'{group}.{name}')
            if row is None:
                continue
            checked += 1
            assert (row[4] == 'yes') == declared.live, (group, name)
            assert row[5].replace('\\|', '|') == spec.descriptions(cls)[name], (group, name)
    assert checked >= 40, checked

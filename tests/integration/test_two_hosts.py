"""The graph over two network namespaces joined by a veth pair gives the engine's metrics.

Needs root and iproute2 (it creates and removes its own namespaces); skipped otherwise.
"""
from __future__ import annotations

import os
import shutil
import subprocess

import numpy as np
import pytest

from pmlsm_sim.bench.engine import Engine
from pmlsm_sim.bench.scenario import load_scenario


def _netns_available() -> bool:
    if os.geteuid() != 0 or not shutil.which('ip'):
        return False
    probe = subprocess.run(['ip', 'netns', 'add', 'pmlsm-probe'], capture_output=True)
    subprocess.run(['ip', 'netns', 'del', 'pmlsm-probe'], capture_output=True)
    return probe.returncode == 0


@pytest.mark.timeout(240)
@pytest.mark.skipif(not _netns_available(), reason='needs root and ip netns')
def test_sim_and_controllers_on_two_hosts_match_the_engine(tmp_path, ros_domain):
    from pmlsm_sim.commands.hosts import run_two_hosts
    result, link = run_two_hosts('paper-noload-vgacc', tmp_path, 1.0, ros_domain)
    engine = Engine(load_scenario('paper-noload-vgacc', {'duration_s': 1.0})).run()
    print('two hosts: link bytes', link['link_bytes'], 'wall', round(link['wall_s'], 2), 's')
    assert result.metrics['axes'] == engine.metrics['axes']
    assert np.array_equal(result.trace.position, engine.trace.position)
    # Every sample's state and commands crossed the link: well over 1000 x 100 bytes each way.
    assert link['link_bytes']['tx_bytes'] > 100_000 and link['link_bytes']['rx_bytes'] > 100_000
    leftover = subprocess.run(['ip', 'netns', 'list'], capture_output=True, text=True).stdout
    assert 'pmlsm-' not in leftover

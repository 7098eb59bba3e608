"""Machine-wide ROS_DOMAIN_ID claims (pmlsm_msgs_py.runtime.domains)."""
from __future__ import annotations

import subprocess
import sys

import pytest

from pmlsm_msgs_py.runtime.domains import claim_domain


@pytest.fixture
def lock_dir(tmp_path, monkeypatch):
    monkeypatch.setenv('PMLSM_DOMAIN_LOCK_DIR', str(tmp_path))
    return tmp_path


def test_claims_are_exclusive_until_released(lock_dir):
    first = claim_domain(10, 12, start=10)
    second = claim_domain(10, 12, start=10)
    assert (first.domain_id, second.domain_id) == (10, 11)
    first.release()
    assert claim_domain(10, 12, start=10).domain_id == 10


def test_a_domain_held_by_another_process_is_skipped_and_freed_when_it_exits(lock_dir):
    holder = subprocess.Popen([sys.executable, '-c', (
        'import sys, time\n'
        'from pmlsm_msgs_py.runtime.domains import claim_domain\n'
        'c = claim_domain(20, 21, start=20)\n'
        'print(c.domain_id, flush=True)\n'
        'time.sleep(30)\n')], stdout=subprocess.PIPE, text=True, env={'PMLSM_DOMAIN_LOCK_DIR': str(lock_dir),
                                                                       **_pythonpath()})
    try:
        assert holder.stdout.readline().strip() == '20'
        with claim_domain(20, 21, start=20) as mine:
            assert mine.domain_id == 21
        with pytest.raises(RuntimeError, match=r'no free ROS_DOMAIN_ID in \[20, 20\]'):
            claim_domain(20, 20)
    finally:
        holder.kill()
        holder.wait(timeout=10)
    with claim_domain(20, 20) as again:         # the kernel dropped the dead holder's lock
        assert again.domain_id == 20


def test_ranges_outside_what_fast_dds_can_use_are_refused(lock_dir):
    with pytest.raises(ValueError, match=r'\[0, 101\]'):
        claim_domain(90, 120)


def _pythonpath() -> dict[str, str]:
    import os
    return {k: v for k, v in os.environ.items() if k in ('PATH', 'PYTHONPATH', 'HOME')}


def test_a_run_lock_refuses_a_second_run_on_the_domain_naming_the_first(lock_dir):
    from pmlsm_msgs_py.runtime.domains import DomainBusy, RunLock
    holder = subprocess.Popen([sys.executable, '-c', (
        'import sys, time\n'
        'from pmlsm_msgs_py.runtime.domains import RunLock\n'
        'lock = RunLock(33, "pmlsm launch first --out /runs/first")\n'
        'print("held", flush=True)\n'
        'time.sleep(30)\n')], stdout=subprocess.PIPE, text=True, env={**__import__('os').environ,
                                                                    'PMLSM_DOMAIN_LOCK_DIR': str(lock_dir)})
    try:
        assert holder.stdout.readline().strip() == 'held'
        with pytest.raises(DomainBusy, match=rf'ROS_DOMAIN_ID=33 is in use by another run \(pid {holder.pid}, '
                                             r'pmlsm launch first --out /runs/first'):
            RunLock(33)
        RunLock(34).release()                               # another domain is free
    finally:
        holder.kill()
        holder.wait()
    RunLock(33).release()                                   # freed when its holder ended


def test_the_domain_probe_counts_graph_writers_and_graph_nodes_not_lookers():
    from pmlsm_msgs_py.runtime.domain_probe import clashes
    found = [{'node': '/_ros2cli_daemon_0_abc', 'writes': ['/parameter_events', '/rosout']},
             {'node': '/_ros2cli_12', 'writes': ['/rosout']},                 # ros2 topic echo
             {'node': '/recorder', 'writes': ['/rosout']},
             {'node': '/sim', 'writes': ['/clock', '/pmlsm/drive/state', '/rosout']},
             {'node': '/axis2', 'writes': []},                                # a graph still starting
             {'node': '/stray', 'writes': ['/pmlsm/coordinator/setpoint']}]
    assert clashes(found, ['axis1', 'axis2']) == [
        '/sim (writes /clock, /pmlsm/drive/state)', '/axis2 (a node of a graph)',
        '/stray (writes /pmlsm/coordinator/setpoint)']

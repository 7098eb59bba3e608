"""No process of a running graph uses Fast DDS's shared-memory transport
(pmlsm_msgs_py.core.dds_profiles): a process killed while it held a shared-memory port's mutex
once left the sim's state publish waiting for 90 s. Checked on what the kernel says each
process of the run has mapped: a process that receives, or sends, through shared memory maps
a ``/dev/shm/fastrtps_port*`` segment."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

PMLSM = str(Path(sys.executable).with_name('pmlsm'))


def run_processes(log_dir: str) -> dict[int, str]:
    """The processes whose ROS_LOG_DIR is ``log_dir`` (the run's), by pid: their program."""
    found = {}
    for entry in Path('/proc').iterdir():
        if not entry.name.isdigit():
            continue
        try:
            environ = (entry / 'environ').read_bytes().split(b'\0')
            argv = (entry / 'cmdline').read_bytes().split(b'\0')
        except OSError:
            continue
        if f'ROS_LOG_DIR={log_dir}'.encode() in environ and len(argv) > 1:
            found[int(entry.name)] = Path(argv[1].decode()).name
    return found


def shared_memory_ports(pid: int) -> set[str]:
    try:
        maps = Path(f'/proc/{pid}/maps').read_text()
    except OSError:
        return set()
    return {line.split()[-1] for line in maps.splitlines() if '/dev/shm/fastrtps_port' in line}


@pytest.mark.timeout(240)
@pytest.mark.parametrize('layout, expected', [
    (['--composed', '--separate', 'coordinator', '--record'], {'composed', 'coordinator_node', 'recorder'}),
    (['--record'], {'sim_node', 'axis_node', 'identifier_node', 'coordinator_node', 'recorder'}),
], ids=['composed-and-a-separate-node-recorded', 'process-per-node-recorded'])
def test_no_process_of_the_graph_maps_a_shared_memory_port(tmp_path, ros_domain, reap, layout, expected):
    out = tmp_path / 'run'
    env = {k: v for k, v in os.environ.items() if k not in ('FASTRTPS_DEFAULT_PROFILES_FILE',
                                                             'FASTDDS_DEFAULT_PROFILES_FILE')}
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    graph = subprocess.Popen([PMLSM, 'launch', 'paper-noload-vgacc', '--mode', 'lockstep', '--duration', '4',
                              *layout, '--out', str(out), '--domain-id', str(ros_domain)],
                             env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    seen: dict[int, str] = {}
    mapped: dict[str, set[str]] = {}
    deadline = time.monotonic() + 200
    try:
        while graph.poll() is None and time.monotonic() < deadline:
            for pid, program in run_processes(str(out / 'ros_log')).items():
                seen[pid] = program
                ports = shared_memory_ports(pid)
                if ports:
                    mapped.setdefault(f'{program} ({pid})', set()).update(ports)
            time.sleep(0.2)
        stdout, stderr = graph.communicate(timeout=60)
    finally:
        if graph.poll() is None:
            graph.kill()
            graph.communicate()
    assert graph.returncode == 0, stderr[-2000:]
    assert json.loads((out / 'metrics.json').read_text())['status'] == 'ok'
    programs = set(seen.values())
    assert expected <= programs, f'saw only {sorted(programs)} of the run'
    assert not mapped, f'shared-memory ports mapped: {mapped}'

"""The composed graph in real time as it would drive motors (pmlsm_msgs_py.runtime.realtime): the
drives' clock starts only once sample 0 has been answered, a 20 ms freeze of the control
thread at sample 3 and again mid-run costs a few samples and no fault, and the scheduling
obtained is in the sim's summary. Real processes, real rclpy executors, a domain of the
test's own."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from pmlsm_sim.bench.params import dump_yaml, node_parameters
from pmlsm_sim.bench.scenario import load_scenario

COMPOSED = str(Path(sys.executable).with_name('composed'))
FREEZE_MS = 20
WATCHDOG = 50           # longer than the freeze: the graph must not fault for a stall shorter than its watchdog


def _run_composed(tmp_path: Path, domain: int, duration_s: float, freeze: list[str]) -> dict:
    sc = load_scenario('paper-noload-vgacc', {'duration_s': duration_s})
    params = node_parameters(sc, tmp_path, 'realtime', run_id='rtest')
    # The drives hold the last command as long as the watchdog allows: a stall shorter than
    # it is then bridged by the held command (the default 5 samples, then zero current).
    params['sim']['ros__parameters'].update(watchdog_samples=WATCHDOG, hold_samples=WATCHDOG)
    (tmp_path / 'params.yaml').write_text(dump_yaml(params))
    cmd = [COMPOSED, '--axes', *sc.axis_names, *[a for f in freeze for a in ('--freeze-at', f)],
           '--ros-args', '--params-file', str(tmp_path / 'params.yaml')]
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120, env=env)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return {n: json.loads((tmp_path / f'{n}_summary.json').read_text())
            for n in ('sim', 'axis1', 'axis2', 'axis3', 'identifier', 'coordinator')}


@pytest.mark.timeout(180)
def test_a_freeze_of_the_control_thread_costs_samples_not_a_fault_and_the_start_waits_for_sample_0(
        tmp_path, ros_domain):
    mid = 1500
    out = _run_composed(tmp_path, ros_domain, 3.0, [f'3:{FREEZE_MS}', f'{mid}:{FREEZE_MS}'])
    sim = out['sim']
    rt = sim['realtime']
    print('realtime:', {k: v for k, v in rt.items() if k not in ('scheduling',)})
    print('scheduling:', rt['scheduling'])
    # The start: every axis answered sample 0 before the drives' clock started, so the first
    # tick found every command of sample 0 in (the tick source is the composed control loop).
    assert rt['tick_source'] == 'control loop'
    assert rt['first_answer_ms'] is not None and rt['first_answer_ms'] < 1000
    # No drive fault, nobody uncoupled, no node refused a state of the run as future or stale.
    assert sim['faults'] == [] and sim['faulted_at_end'] == []
    for axis in ('axis1', 'axis2', 'axis3'):
        assert out[axis]['coordinator_lost'] == [], out[axis]['coordinator_lost']
        assert out[axis]['rejected_detail'] == {}, out[axis]['rejected_detail']
    assert out['coordinator']['rejected_detail'] == {} and out['identifier']['rejected_detail'] == {}
    # No hold for a drive's sake (an axis's own following-error window may still trip on a
    # slow sample mid-move elsewhere in the run: 1 of 9 runs on 2026-12-21, at sample 576).
    assert not [h for h in out['coordinator'].get('holds', []) if any(c.startswith('sim/') for c in h['because'])]
    # Each freeze passes 20 slots without a tick (the drives keep the wall clock, holding the
    # last commands); after it the graph answers within the sample again: every state was
    # taken (above), the commands the drives held were never older than the longest stall
    # and a few samples, and the typical state -> command latency is a fraction of the
    # period. The longest stall is the freeze, or one the host made that was longer (a
    # fresh-clone CI run on 2026-12-25: the hypervisor took 820 ms of the control CPU in
    # the 3 s run and one stall lasted 26 samples; the graph caught up after it as after
    # the freeze). How many deadlines a loaded machine misses besides is a benchmark
    # figure, not a test's.
    assert rt['overrun_periods'] >= 2 * (FREEZE_MS - 1)
    assert rt['control_loop']['late_wakeups'] >= 2
    assert rt['max_misses_in_a_row'] >= FREEZE_MS - 1, rt
    longest_stall = max(FREEZE_MS, rt['max_misses_in_a_row'])
    assert rt['max_command_age_samples'] <= longest_stall + 5, rt
    assert rt['latency_us']['p50'] < 1000, rt['latency_us']
    sched = rt['scheduling']
    assert set(sched) >= {'policy', 'priority', 'cpus', 'other_cpus', 'memory_locked', 'warnings'}
    with open('/proc/self/status') as status:
        caps = int(next(line for line in status if line.startswith('CapEff:')).split()[1], 16)
    if caps >> 23 & 1 and caps >> 14 & 1:      # CAP_SYS_NICE and CAP_IPC_LOCK (root in a container may lack them)
        assert sched['policy'] == 'SCHED_FIFO' and sched['priority'] == 50 and sched['memory_locked']
        cpus = sorted(os.sched_getaffinity(0))
        if len(cpus) >= 2:
            assert sched['cpus'] == cpus[-1:] and sched['other_cpus'] == cpus[:-1]


def test_bad_real_time_options_are_one_line_and_exit_2(tmp_path):
    pmlsm = str(Path(sys.executable).with_name('pmlsm'))
    cpus = sorted(os.sched_getaffinity(0))
    cases = [(['--rt-priority', '0'], '--rt-priority 0: allowed 1-99'),
             (['--rt-priority', '100'], '--rt-priority 100: allowed 1-99'),
             (['--cpus', '99'], '--cpus 99: this process may use CPUs'),
             (['--cpus', ','.join(map(str, cpus))], 'leaves no CPU for the rest'),
             (['--cpus', 'x'], '--cpus \'x\': expected CPU numbers')]
    for extra, expected in cases:
        proc = subprocess.run([pmlsm, 'launch', 'paper-noload-vgacc', '--mode', 'realtime', '--composed',
                               '--out', str(tmp_path / 'run'), *extra], capture_output=True, text=True, timeout=60)
        assert proc.returncode == 2, (extra, proc.stderr)
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and expected in lines[0], (extra, proc.stderr)
        assert not (tmp_path / 'run').exists()

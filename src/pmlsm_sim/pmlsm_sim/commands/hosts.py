"""The graph split over two hosts: the drives on one, the controllers on the other.

Users who outgrow one computer put the drives' bridge (here the sim node) next to the motors
and the axis, identifier and coordinator nodes elsewhere; DDS carries the topics between
them. This module shows it on one machine with two *network namespaces* joined by a veth
pair (the project's own test hosts; needs root and iproute2):

    drives   10.77.0.1/24 --- veth --- 10.77.0.2/24   control
    sim_node                            axis nodes, identifier, coordinator

Each namespace has only its loopback and its end of the link, so every byte between the two
crosses the veth pair. Discovery: ``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET`` with
``ROS_STATIC_PEERS`` set to the other host, and ``FASTDDS_BUILTIN_TRANSPORTS=UDPv4`` so Fast
DDS does not take its shared-memory shortcut between processes of one machine (real hosts
share no memory). The run is the same lockstep run as ``pmlsm launch``: same parameter
files, same traces, same metrics.
"""
from __future__ import annotations

import os
import signal
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

from pmlsm_msgs_py.core import dds_profiles
from pmlsm_sim.bench.engine import RunResult
from pmlsm_sim.bench.scenario import load_scenario
from pmlsm_sim.commands.launch import LaunchError, Launcher, node_command, ros_environment

DRIVES_IP, CONTROL_IP = '10.77.0.1', '10.77.0.2'


@dataclass
class TwoHosts:
    """Names of the two namespaces and their veth ends (unique per run)."""

    tag: str

    @property
    def drives(self) -> str:
        return f'pmlsm-{self.tag}-drives'

    @property
    def control(self) -> str:
        return f'pmlsm-{self.tag}-control'

    def _ip(self, *args: str) -> None:
        subprocess.run(['ip', *args], check=True, capture_output=True, text=True)

    def create(self) -> None:
        """Two namespaces, lo up in each, a veth pair between them with one /24 address each."""
        self.destroy()
        a, b = self.drives, self.control
        self._ip('netns', 'add', a)
        self._ip('netns', 'add', b)
        va, vb = f'va{self.tag}'[:15], f'vb{self.tag}'[:15]
        self._ip('link', 'add', va, 'type', 'veth', 'peer', 'name', vb)
        self._ip('link', 'set', va, 'netns', a)
        self._ip('link', 'set', vb, 'netns', b)
        for ns, dev, ip in ((a, va, DRIVES_IP), (b, vb, CONTROL_IP)):
            self._ip('-n', ns, 'link', 'set', 'lo', 'up')
            self._ip('-n', ns, 'addr', 'add', f'{ip}/24', 'dev', dev)
            self._ip('-n', ns, 'link', 'set', dev, 'up')

    def destroy(self) -> None:
        for ns in (self.drives, self.control):
            subprocess.run(['ip', 'netns', 'del', ns], capture_output=True)

    def link_bytes(self) -> dict[str, int]:
        """Bytes sent and received on the drives' end of the link."""
        va = f'va{self.tag}'[:15]
        out = {}
        for key in ('rx_bytes', 'tx_bytes'):
            res = subprocess.run(['ip', 'netns', 'exec', self.drives, 'cat', f'/sys/class/net/{va}/statistics/{key}'],
                                 capture_output=True, text=True)
            out[key] = int(res.stdout.strip() or 0)
        return out


def run_two_hosts(name: str, out: Path, duration_s: float | None = None, domain_id: int = 42,
                  timeout_s: float = 600.0) -> tuple[RunResult, dict]:
    """Run scenario ``name`` in lockstep with the sim in one namespace and the controllers in
    the other; returns the run (same metrics document as ``pmlsm launch``) and link figures."""
    sc = load_scenario(name, {'duration_s': duration_s})
    launcher = Launcher(sc, out, 'lockstep', False, domain_id)
    params = launcher.prepare()
    hosts = TwoHosts(f'{os.getpid() % 10000}')
    procs: list[tuple[str, subprocess.Popen]] = []
    hosts.create()
    try:
        for ns, peer, nodes in (
                (hosts.drives, CONTROL_IP, [('sim', 'pmlsm_sim', 'sim_node')]),
                (hosts.control, DRIVES_IP, [*[(a, 'pmlsm_axis', 'axis_node') for a in sc.axis_names],
                                            ('identifier', 'pmlsm_identification', 'identifier_node'),
                                            ('coordinator', 'pmlsm_coordinator', 'coordinator_node')])):
            env = ros_environment(out, domain_id)
            env.update({'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET', 'ROS_STATIC_PEERS': peer,
                        'FASTDDS_BUILTIN_TRANSPORTS': 'UDPv4'})
            env = dds_profiles.with_profile(env)   # no loopback-only profile across hosts
            for node, package, exe in nodes:
                cmd = ['ip', 'netns', 'exec', ns, *node_command(package, exe, [
                    '--ros-args', '--params-file', str(params), '-r', f'__node:={node}'])]
                log = open(out / 'logs' / f'{node}.log', 'wb')
                procs.append((node, subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT,
                                                     stdin=subprocess.DEVNULL, start_new_session=True)))
                log.close()
        start = time.monotonic()
        finishers = {'sim', 'coordinator'}
        while True:
            for node, p in procs:
                rc = p.poll()
                if rc is not None and (rc != 0 or node not in finishers):
                    raise LaunchError(f'node {node!r} exited with status {rc} (log: {out / "logs" / node}.log)')
            if all(p.poll() == 0 for node, p in procs if node in finishers):
                break
            if time.monotonic() - start > timeout_s:
                raise LaunchError(f'the two-host run did not finish within {timeout_s:.0f} s')
            time.sleep(0.1)
        wall = time.monotonic() - start
        link = hosts.link_bytes()
    finally:
        for sig, wait in ((signal.SIGINT, 5.0), (signal.SIGKILL, 2.0)):
            live = [p for _, p in procs if p.poll() is None]
            for p in live:
                try:
                    os.killpg(p.pid, sig)
                except ProcessLookupError:
                    pass
            end = time.monotonic() + wait
            while time.monotonic() < end and any(p.poll() is None for p in live):
                time.sleep(0.05)
        hosts.destroy()
    result = launcher.collect(wall)
    result.metrics['engine'] = 'ros-two-hosts'
    return result, {'link_bytes': link, 'wall_s': wall}

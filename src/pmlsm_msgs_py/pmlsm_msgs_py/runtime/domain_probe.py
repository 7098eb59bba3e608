"""Who is on a ROS domain: ``python -m pmlsm_msgs_py.runtime.domain_probe --wait 1.0``.

Joins the domain of ``ROS_DOMAIN_ID`` (localhost-only discovery, as every process of the
bench) with one node that publishes and subscribes nothing, waits ``--wait`` seconds for
discovery, and prints one JSON line: every other node with the topics it writes. The
launcher runs it before it starts a graph (:func:`clashes`), so that a second run on a
domain that is in use is refused before it disturbs the first.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time

import rclpy
from rclpy.node import Node

from pmlsm_msgs_py.core import dds_profiles
from pmlsm_msgs_py.core.errors import OperationError

#: Topics whose writers make a domain busy for the bench: its control topics and /clock.
BUSY_PREFIXES = ('/pmlsm/', '/clock')
#: Names of the graph's own nodes (a graph still starting has no writers yet).
GRAPH_NODES = ('sim', 'coordinator', 'identifier', 'composed', 'recorder')


def probe(wait_s: float) -> list[dict]:
    """Every node discovered on this process's domain within ``wait_s`` and what it writes."""
    rclpy.init(args=[])
    node = Node('pmlsm_domain_probe', start_parameter_services=False, enable_rosout=False)
    try:
        time.sleep(wait_s)             # discovery runs in the middleware's own threads
        found = []
        for name, namespace in node.get_node_names_and_namespaces():
            if name == node.get_name():
                continue
            writes = sorted(t for t, _ in node.get_publisher_names_and_types_by_node(name, namespace))
            found.append({'node': f'{namespace.rstrip("/")}/{name}', 'writes': writes})
        return found
    finally:
        node.destroy_node()
        rclpy.shutdown()


def clashes(found: list[dict], axis_names: list[str]) -> list[str]:
    """The nodes of ``found`` that make the domain busy for a graph: those writing a control
    topic of the bench (or /clock), and those named like the graph's own nodes. Tools that
    only look (the ros2 CLI daemon, ``ros2 topic echo``, a recorder) write none of them."""
    names = set(GRAPH_NODES) | set(axis_names)
    out = []
    for entry in found:
        writes = [t for t in entry['writes'] if t.startswith(BUSY_PREFIXES)]
        base = entry['node'].rsplit('/', 1)[-1]
        if writes:
            out.append(f'{entry["node"]} (writes {", ".join(writes)})')
        elif base in names and base != 'recorder':
            out.append(f'{entry["node"]} (a node of a graph)')
    return out


def run_probe(env: dict[str, str], wait_s: float = 1.0, timeout_s: float = 30.0) -> list[dict]:
    """Run the probe in a process of its own with ``env`` (its domain and discovery range);
    raises RuntimeError if it fails."""
    proc = subprocess.run([sys.executable, '-m', 'pmlsm_msgs_py.runtime.domain_probe', '--wait', str(wait_s)], env=env,
                          capture_output=True, text=True, timeout=timeout_s, stdin=subprocess.DEVNULL)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith('[')]
    if proc.returncode != 0 or not lines:
        tail = (proc.stderr.strip().splitlines() or [''])[-1]
        raise OperationError(f'the domain probe failed (status {proc.returncode}): {tail}')
    return json.loads(lines[-1])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='python -m pmlsm_msgs_py.runtime.domain_probe',
                                     description=__doc__.split('\n')[0])
    parser.add_argument('--wait', type=float, default=1.0, help='discovery time, s (default 1.0)')
    args = parser.parse_args(argv)
    dds_profiles.on_this_host()
    print(json.dumps(probe(args.wait)), flush=True)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())

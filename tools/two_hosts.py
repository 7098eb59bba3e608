"""Run a scenario with the sim and the controllers on two network namespaces (needs root).

    sudo .venv/bin/python tools/two_hosts.py [SCENARIO] [--duration T] [--out DIR]

Prints the metrics next to the in-process engine's and the bytes that crossed the link.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from pmlsm_sim.commands.api import metrics_table
from pmlsm_sim.bench.results import write_run
from pmlsm_sim.bench.engine import Engine
from pmlsm_sim.commands.hosts import run_two_hosts
from pmlsm_sim.bench.scenario import load_scenario


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('scenario', nargs='?', default='paper-noload-vgacc')
    parser.add_argument('--duration', type=float, default=2.0)
    parser.add_argument('--out', default='runs/two-hosts')
    parser.add_argument('--domain-id', type=int, default=42)
    args = parser.parse_args(argv)
    out = Path(args.out)
    result, link = run_two_hosts(args.scenario, out, args.duration, args.domain_id)
    write_run(result, out)
    engine = Engine(load_scenario(args.scenario, {'duration_s': args.duration})).run().metrics
    print(metrics_table({'two hosts': result.metrics, 'engine': engine}, args.scenario))
    same = result.metrics['axes'] == engine['axes']
    print(f"\nlink: {link['link_bytes']['tx_bytes']} B sent, {link['link_bytes']['rx_bytes']} B received by the "
          f"drives' host; metrics {'identical to' if same else 'DIFFERENT from'} the engine's")
    return 0 if same else 1


if __name__ == '__main__':
    sys.exit(main())

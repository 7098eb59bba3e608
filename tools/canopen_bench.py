"""The drive bridge on the bus (issue 30): frames per second, bus load and the per-sample cost.

``python tools/canopen_bench.py [--samples N] [--axes N]``: simulated CiA 402 drives of the
paper's cabinet and the bridge's drives on python-can's virtual bus in this process, as
``pmlsm launch --drives canopen-sim`` runs them, stepped as fast as they go (no ROS):

* the bus: every frame on the channel counted by a listener of its own for the run (SYNC,
  RPDO, TPDO, heartbeat, EMCY), per second of bus time at the sample rate, and the load
  that is of 1 Mbit/s: CAN 2.0A frame bits 47 + 8 x data bytes, and with the worst case of
  bit stuffing (one stuff bit per 4 of the 34 + 8 x data bytes that are stuffed);
* the cost: the bridge's sample (``CanopenDrives.apply`` + ``measure``, the simulated
  drives answering in the same thread) without the listener, wall and CPU per sample.
"""
from __future__ import annotations

import argparse
import sys
import time
from collections import Counter

import can
import canopen
import numpy as np

from pmlsm_sim.cabinet import cabinet_from, declarations
from pmlsm_sim.canopen.bridge import CanopenDrives
from pmlsm_sim.canopen.simulated import SimulatedCanopenCabinet

KINDS = ((0x080, 'SYNC/EMCY'), (0x180, 'TPDO1'), (0x200, 'RPDO1'), (0x280, 'TPDO2'), (0x300, 'RPDO2'),
         (0x580, 'SDO'), (0x700, 'heartbeat'))


def kind(can_id: int) -> str:
    base = can_id & ~0x7F
    if can_id == 0x80:
        return 'SYNC'
    return next((name for b, name in KINDS if b == base), f'0x{can_id:X}')


def graph(n_axes: int, n_samples: int, channel: str, sample_time_s: float = 1e-3):
    axes = [f'axis{i + 1}' for i in range(n_axes)]
    values = {name: default for name, (default, _) in declarations(axes).items()}
    cab = cabinet_from(axes, values)
    sim_net = canopen.Network().connect(interface='virtual', channel=channel)
    net = canopen.Network().connect(interface='virtual', channel=channel)
    sim = SimulatedCanopenCabinet(cab.drives(n_samples + 10, sample_time_s), list(range(1, n_axes + 1)),
                                  [m.peak_force_N / 3 for m in cab.motors], sim_net)
    drives = CanopenDrives(net, list(range(1, n_axes + 1)), sample_time_s, peers=[sim_net])
    drives.configure()
    drives.measure()
    return sim, drives, (sim_net, net)


def bus_figures(n_axes: int, n_samples: int) -> dict:
    sim, drives, nets = graph(n_axes, n_samples, f'pmlsm-bench-bus-{time.monotonic_ns()}')
    listener = can.Bus(interface='virtual', channel=nets[0].bus.channel_id)
    frames: Counter[str] = Counter()
    bits: Counter[str] = Counter()
    stuffed: Counter[str] = Counter()
    iq = np.zeros(n_axes)
    start = time.monotonic()
    for k in range(n_samples):
        iq[:] = 0.2 * np.sin(0.01 * k)
        drives.apply(iq)
        drives.measure()
        while (msg := listener.recv(0)) is not None:
            name = kind(msg.arbitration_id)
            frames[name] += 1
            bits[name] += 47 + 8 * msg.dlc
            stuffed[name] += 47 + 8 * msg.dlc + (34 + 8 * msg.dlc - 1) // 4
    wall = time.monotonic() - start
    listener.shutdown()
    for net in nets:
        net.disconnect()
    # Per second of the run: the cyclic frames (SYNC, PDOs of the samples) per sample time, the
    # timed ones (heartbeats, the statusword's event timer) per second of wall time.
    samples_s = n_samples * drives.sample_time_s
    timed = ('heartbeat', 'TPDO2')

    def per_s(counts: Counter[str]) -> dict[str, float]:
        return {k: v / (wall if k in timed else samples_s) for k, v in sorted(counts.items())}
    rates = per_s(frames)
    return {'frames_per_s': rates, 'total_per_s': sum(rates.values()),
            'load_pct': sum(per_s(bits).values()) / 1e6 * 100,
            'load_stuffed_pct': sum(per_s(stuffed).values()) / 1e6 * 100, 'wall_s': wall, 'trips': drives.trips}


def cost_figures(n_axes: int, n_samples: int) -> dict:
    sim, drives, nets = graph(n_axes, n_samples, f'pmlsm-bench-cost-{time.monotonic_ns()}')
    iq = np.zeros(n_axes)
    wall, cpu = [], []
    for k in range(n_samples):
        iq[:] = 0.2 * np.sin(0.01 * k)
        t, c = time.perf_counter_ns(), time.thread_time_ns()
        drives.apply(iq)
        drives.measure()
        wall.append(time.perf_counter_ns() - t)
        cpu.append(time.thread_time_ns() - c)
    for net in nets:
        net.disconnect()
    w, c = np.array(wall[100:]) / 1e3, np.array(cpu[100:]) / 1e3
    return {'wall_us': (np.percentile(w, 50), np.percentile(w, 99), w.max()),
            'cpu_us': (np.percentile(c, 50), np.percentile(c, 99), c.max())}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--samples', type=int, default=5000)
    parser.add_argument('--axes', type=int, default=3)
    opts = parser.parse_args(argv)
    bus = bus_figures(opts.axes, opts.samples)
    print(f'bus, {opts.axes} axes at 1 kHz ({opts.samples} samples): {bus["total_per_s"]:.0f} frames/s '
          f'({", ".join(f"{k} {v:.0f}" for k, v in bus["frames_per_s"].items())}); load {bus["load_pct"]:.1f} % '
          f'of 1 Mbit/s ({bus["load_stuffed_pct"]:.1f} % with worst-case bit stuffing); trips {bus["trips"]}')
    cost = cost_figures(opts.axes, opts.samples)
    print('the bridge\'s sample with the simulated drives answering in its thread, p50 / p99 / max: '
          f'wall {" / ".join(f"{v:.0f}" for v in cost["wall_us"])} us, '
          f'CPU {" / ".join(f"{v:.0f}" for v in cost["cpu_us"])} us')
    return 0


if __name__ == '__main__':
    sys.exit(main())

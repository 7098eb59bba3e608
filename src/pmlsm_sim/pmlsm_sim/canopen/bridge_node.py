"""``ros2 run pmlsm_sim drive_bridge``: the drive side of the graph over CiA 402 drives on CANopen.

It takes the sim node's place (the same node name ``sim``, topics, services and contract:
:class:`pmlsm_sim.drive_side.node.DriveSideNode`) over :class:`pmlsm_sim.canopen.bridge.
CanopenDrives`: at configure it maps, scales and enables every drive (a drive that does not
answer or will not take cyclic synchronous torque mode fails the configure, naming its node
id, and nothing is enabled); each sample is one SYNC on the bus. ``drives:=canopen-sim``
puts simulated CiA 402 drives of the scenario's cabinet (:mod:`pmlsm_sim.canopen.simulated`)
on python-can's virtual bus in this process; ``drives:=canopen`` speaks to the drives on
``can_interface`` / ``can_channel`` (``node_ids`` in the axes order).

Real drives need ``mode:=realtime`` (they hold their torque between SYNCs). The
``quick_stop.*`` parameters are the simulated drives' ramp; a real drive stops on its own.
Not safety-rated: STO and the hardware enable stay outside the bridge.
"""
from __future__ import annotations

import os

import canopen
import numpy as np
from rcl_interfaces.msg import ParameterType

from pmlsm_msgs_py.core.quickstop import QuickStopConfig
from pmlsm_msgs_py.core.spec import specs
from pmlsm_msgs_py.runtime.callback_timing import committed
from pmlsm_msgs_py.runtime.main import run_nodes
from pmlsm_msgs_py.runtime.parameters import declare, declare_axes, declare_field
from pmlsm_sim.canopen.bridge import CanopenDrives
from pmlsm_sim.canopen.params import BridgeParams, check_node_ids
from pmlsm_sim.canopen.simulated import SimulatedCanopenCabinet
from pmlsm_sim.drive_side.interface import Drives
from pmlsm_sim.drive_side.node import DriveSideNode
from pmlsm_sim.errors import SimConfigError
from pmlsm_sim.sim_node import declare_cabinet

__all__ = ['DriveBridgeNode', 'main']


class DriveBridgeNode(DriveSideNode):
    """The drive side over CiA 402 drives on CANopen (see the module docstring)."""

    def __init__(self, node_name: str = 'sim', **node_kwargs) -> None:
        self.networks: list[canopen.Network] = []
        self.sim_cabinet: SimulatedCanopenCabinet | None = None
        self.disabled = False
        super().__init__(node_name, **node_kwargs)

    def build_drives(self, quick_stop: QuickStopConfig) -> tuple[list[str], Drives, np.ndarray]:
        """The bridge's parameters; with simulated drives, the cabinet's too and the drives on
        the virtual bus; then every drive configured and enabled."""
        own = {name: declare_field(self, BridgeParams, name) for name in specs(BridgeParams)}
        simulated = own['drives'] == 'canopen-sim'
        if not simulated and self.mode != 'realtime':
            # A drive in cyclic synchronous torque mode holds its torque between SYNCs: the
            # bus must be clocked at T_s, which lockstep (SYNC at the graph's pace) does not do.
            raise SimConfigError(f"drives = 'canopen' needs mode = 'realtime' (got {self.mode!r}): real drives "
                                 'hold their torque between SYNCs, which only real time sends every T_s')
        if simulated:
            self.cabinet = declare_cabinet(self)
            axes = list(self.cabinet.axes)
        else:
            axes = declare_axes(self)
        ids = check_node_ids(declare(self, 'node_ids', list(range(1, len(axes) + 1)), 'the CANopen node id of '
                                     "each axis's drive, in the axes order", read_only=True,
                                     array_type=ParameterType.PARAMETER_INTEGER_ARRAY), len(axes))
        channel = own['can_channel'] or f'pmlsm-{self.run_id or os.getpid()}'   # a virtual channel of its own
        if simulated:
            plant = self.cabinet.drives(self.n_samples, self.sample_time_s, quick_stop)
            plant.warm_up()
            rated = [m.peak_force_N * own['sim_rated_force_share'] for m in self.cabinet.motors]
            self.sim_cabinet = SimulatedCanopenCabinet(plant, ids, rated, self._network('virtual', channel, 0))
        network = self._network('virtual' if simulated else own['can_interface'], channel, own['bitrate'])
        self.bridge = CanopenDrives(network, ids, self.sample_time_s, own['answer_timeout_s'], own['heartbeat_ms'],
                                    peers=[self.sim_cabinet.network] if self.sim_cabinet is not None else [])
        try:
            self.bridge.configure()
        except BaseException:
            self.disabled = True           # the configure disabled what it had enabled
            raise
        peak = np.array(self.bridge.peak_current_A)
        self.get_logger().info(f'{len(ids)} CiA 402 drives enabled (node ids {ids}, '
                               f'{"simulated, virtual bus" if simulated else own["can_interface"]} {channel})')
        return axes, self.bridge, peak

    def _network(self, interface: str, channel: str, bitrate: int) -> canopen.Network:
        network = canopen.Network()
        kwargs = {'bitrate': bitrate} if bitrate and interface != 'virtual' else {}
        network.connect(interface=interface, channel=channel, **kwargs)
        self.networks.append(network)
        return network

    def allocate_trace(self, n: int) -> None:
        super().allocate_trace(n)
        if self.sim_cabinet is not None:
            self.trace_true = committed((self.n_samples, n))       # simulated drives: the true positions, m
            self.trace_true_v = committed((self.n_samples, n))     # and velocities, m/s
            self.trace_iq = committed((self.n_samples, n))         # the i_q their current loops reached, A

    def record_measurement(self, k: int) -> None:
        if self.sim_cabinet is not None:
            plant = self.sim_cabinet.drives.plant
            self.trace_true[k] = plant.position_m
            self.trace_true_v[k] = plant.velocity_mps
            self.trace_iq[k] = plant.current_dq_A[:, 1]

    def trace_arrays(self) -> dict[str, np.ndarray]:
        arrays = super().trace_arrays()
        if self.sim_cabinet is not None:
            arrays.update(true_position=self.trace_true, true_velocity=self.trace_true_v, iq=self.trace_iq)
        return arrays

    def drive_figures(self) -> dict[str, object]:
        doc: dict[str, object] = {'bus': {'syncs': self.bridge.syncs, 'node_ids': self.bridge.node_ids,
                                          'malformed_frames': self.bridge.malformed_frames,
                                          'undecodable_frames': self.bridge.undecodable_frames}}
        if self.sim_cabinet is not None:
            doc['simulated_drives'] = self.sim_cabinet.figures()
        return doc

    def finish(self) -> None:
        """The end of the run: the outputs, then every drive's voltage off (NMT pre-operational)."""
        super().finish()
        self._disable()

    def on_exit(self) -> None:
        """SIGINT/SIGTERM: every axis brought to rest on the drives' quick stop, then voltage off
        (also when the run never started: the drives were enabled at configure)."""
        super().on_exit()
        self._disable()

    def _disable(self) -> None:
        bridge = getattr(self, 'bridge', None)     # none: the configure failed before (it disabled them)
        if bridge is not None and not self.disabled:
            self.disabled = True
            bridge.disable()

    def destroy_node(self) -> None:
        self._disable()
        for network in self.networks:
            network.disconnect()
        self.networks = []
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    return run_nodes([DriveBridgeNode], args, done=lambda nodes: nodes[0].finished)


if __name__ == '__main__':
    raise SystemExit(main())

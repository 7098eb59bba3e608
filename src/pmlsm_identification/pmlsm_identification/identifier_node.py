"""``ros2 run pmlsm_identification identifier_node``: online M and B of every mover.

Takes the drives' state (/pmlsm/drive/state: encoder positions y_k and the thrust command
F_(k-1) each drive held since the previous sample), runs the RLS identifier and publishes
a1, a2, b0, b1, M, B, K and convergence per axis on /pmlsm/identifier/estimates, stamped
with the state sample used. States are used in sample order, each exactly once (the sample
protocol, :mod:`pmlsm_msgs_py.core.protocol`); malformed, foreign, stale and future states are
refused and counted by kind, and the counts are logged (and written to
``identifier_summary.json`` in ``output_dir``, if set) at shutdown. A second writer of the
drive state is reported on /pmlsm/faults (ERROR ``foreign_writer``; the coordinator then
holds every axis).
"""
from __future__ import annotations

from collections import Counter

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from pmlsm_msgs_py.runtime import intra
from pmlsm_msgs_py.contract import topics
from pmlsm_msgs_py.runtime.lifecycle import GraphNode, MatchNeed
from pmlsm_msgs_py.runtime.callback_timing import callback_timing
from pmlsm_msgs_py.core.protocol import SampleClock, SequentialInbox, StateStream, run_refusal, samples_spanned
from pmlsm_msgs_py.core.graph_params import GraphParams
from pmlsm_msgs_py.runtime.watching import FirstSampleGate, WriterWatch, wall_timer
from pmlsm_msgs_py.runtime.parameters import (config_from_parameters, declare_config, declare_axes, declare_field,
                                              declare_nominal_models, declare_run_id, keep_clock_fixed)
from pmlsm_msgs_py.runtime.main import run_nodes, write_summary
from pmlsm_msgs_py.contract.views import ERROR, OK, AxisFault, ContractError, Estimates, FaultReport, decode_state

from .identifier import IdentifierConfig, MoverIdentifier
from pmlsm_identification.errors import IdentificationConfigError


class IdentifierNode(GraphNode):
    """The identifier of all axes as a node (see the module docstring)."""

    def __init__(self, node_name: str = 'identifier', **node_kwargs) -> None:
        super().__init__(node_name, **node_kwargs)

    def configure_node(self) -> None:           # GraphNode.configure_node: parameters, kernels, endpoints
        self.axes = declare_axes(self)
        self.mode = declare_field(self, GraphParams, 'mode')
        self.run_id = declare_run_id(self)
        keep_clock_fixed(self)
        self.output_dir = declare_field(self, GraphParams, 'output_dir')
        self.timing = callback_timing(declare_field(self, GraphParams, 'profile_callbacks'))
        n = len(self.axes)
        nominal_mass, nominal_friction = declare_nominal_models(self, n)
        declare_config(self, 'identification', IdentifierConfig())
        config = config_from_parameters(self, 'identification', IdentifierConfig)
        if len(nominal_mass) != n or len(nominal_friction) != n:
            raise IdentificationConfigError(f'nominal_mass_kg, nominal_friction_Nspm: need {n} values each (one per '
                                            'axis)')
        self.identifier = MoverIdentifier(n, config, np.array(nominal_mass), np.array(nominal_friction))
        # Load the numba kernels on a throwaway identifier, so the first sample is not late.
        warm = MoverIdentifier(n, config, np.array(nominal_mass), np.array(nominal_friction))
        for k in range(6):
            warm.update(k * config.sample_time_s, config.sample_time_s, np.full(n, 1e-4 * k * k), np.full(n, 10.0))
        self.sample_time_s = config.sample_time_s
        self.period_ns = int(round(self.sample_time_s * 1e9))
        self.pub = intra.create_publisher(self, JointState, topics.ESTIMATES, topics.CONTROL_QOS)
        # Lockstep: the states that arrive while the first estimates wait for their readers.
        self.first_estimates = FirstSampleGate(self, lambda: self.pub.get_subscription_count(), topics.ESTIMATES)
        self._held: list[JointState] = []
        self._hold_timer = None
        self.state_sub = intra.create_subscription(self, JointState, topics.DRIVE_STATE,
                                                   self.timing.wrap('on_state', self.on_state), topics.CONTROL_QOS)
        self.fault_pub = intra.create_publisher(self, DiagnosticArray, topics.FAULTS, topics.FAULTS_QOS)
        self.writers = WriterWatch(self, [topics.DRIVE_STATE], self.on_foreign_writer,
                                   on_clear=lambda: self.report_writers(OK))
        self.create_run_service(Trigger, topics.IDENTIFIER_RESET_FAULTS, self.on_reset_faults)
        # The sample protocol: lockstep takes every state in order, exactly once; real time
        # the newest, within the node's own sample clock.
        self.states: SequentialInbox[None] = SequentialInbox(1)     # one lost state skipped (skip_lost)
        self.states_lost = 0
        self.state_stream = StateStream(SampleClock(self.period_ns))
        self.rejected = 0
        self.rejected_detail: Counter[str] = Counter()
        self.finished = False
        self._msg = JointState()
        self._order: list[int] | None = None
        self._identified_k: int | None = None   # the newest sample identified

    def match_needs(self) -> list[MatchNeed]:
        return [(f'{topics.ESTIMATES} readers', self.pub.get_subscription_count, 1),
                (f'{topics.DRIVE_STATE} writers', lambda: intra.matched_writers(self, self.state_sub), 1)]

    def _refuse(self, kind: str) -> None:
        self.rejected += 1
        self.rejected_detail[kind] += 1

    def on_state(self, msg: JointState) -> None:
        if not self.active:             # deactivated (lifecycle): this node answers nothing
            self._refuse('inactive')
            return
        if self.mode == 'lockstep' and (self._held or not self.first_estimates.open()):
            self._held.append(msg)              # in order; taken once the estimates writer matched
            if self._hold_timer is None:
                self._hold_timer = wall_timer(self, 0.02, self.on_hold_check)
            return
        self.take_state(msg)

    def on_hold_check(self) -> None:
        if not self.active or not self.first_estimates.open():    # deactivated (lifecycle): keep them
            return
        self._hold_timer.cancel()
        held, self._held = self._held, []
        for msg in held:
            self.take_state(msg)

    def take_state(self, msg: JointState) -> None:
        try:
            state, self._order = decode_state(msg, self.axes, self._order, self.period_ns)
        except ContractError as exc:
            self._refuse(exc.kind)
            return
        k = state.stamp_ns // self.period_ns
        why = run_refusal(state.run_id, self.run_id) or (
            self.state_stream.offer(k) if self.mode == 'realtime' else self.states.offer(k, None))
        if why is not None:
            self._refuse(why)
            return
        if self.mode == 'lockstep':
            skipped = self.states.skip_lost()        # the next came: the one expected was lost
            if skipped:
                self.states_lost += skipped
                self.get_logger().warning(f'{skipped} drive state(s) lost before sample {k}: identifying from '
                                          'there on')
                # The coordinator takes the estimates of k - 1 with the state of k: the ones as they stand.
                self.publish_estimates((k - 1) * self.period_ns)
            self.states.take()
        self.identify(state.stamp_ns, state.position_m[self._order], state.applied_thrust_N[self._order])

    def on_foreign_writer(self, topic: str, endpoints: list[str]) -> None:
        """A second writer of the drive state: reported (ERROR, the coordinator holds)."""
        self.get_logger().error(f'foreign writer on {topic}: {", ".join(endpoints)}')
        self.report_writers(ERROR)

    def report_writers(self, level: int) -> None:
        """Report the foreign writer (ERROR) or that it has gone (OK) on /pmlsm/faults."""
        k = max(self.states.expected, self.state_stream.clock.newest)
        axes = [AxisFault(a, ERROR, 'foreign_writer', k, self.writers.describe()) if level == ERROR else AxisFault(a)
                for a in self.axes]
        self.fault_pub.publish(FaultReport(k * self.period_ns, self.get_name(), axes, self.run_id).to_msg())

    def on_reset_faults(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        """Clear the foreign-writer latch (refused while the writer is still there) and report
        again what this node knows, which replaces any report said in its name."""
        if not self.writers.reset():
            response.success, response.message = False, f'not reset: {self.writers.describe()} (still there)'
            return response
        self.report_writers(OK)
        response.success, response.message = True, 'identifier: reported OK again'
        return response

    def on_exit(self) -> None:
        doc = {'rejected': self.rejected, 'rejected_detail': dict(sorted(self.rejected_detail.items())),
               'next_sample': max(self.states.expected, self.state_stream.clock.newest + 1),
               'states_lost': self.states_lost, 'foreign_writers': self.writers.events}
        timing = self.timing.report()
        if timing is not None:
            doc['callback_us'] = timing
        write_summary(self.output_dir, 'identifier', doc, self)
        print(f'[identifier] rejected {self.rejected} {doc["rejected_detail"]}', flush=True)

    def identify(self, stamp_ns: int, position_m: np.ndarray, force_N: np.ndarray) -> None:
        ident = self.identifier
        k = stamp_ns // self.period_ns
        if samples_spanned(k, self._identified_k) > 1:
            ident.restart_history()         # real time, after a stall: the model's rows span one sample each
        self._identified_k = k
        ident.update(stamp_ns * 1e-9, self.sample_time_s, position_m, force_N)
        self.publish_estimates(stamp_ns)

    def publish_estimates(self, stamp_ns: int) -> None:
        """The estimates as they stand, stamped ``stamp_ns``."""
        ident = self.identifier
        # Copies: the identifier updates its arrays in place, and an in-process view is read later.
        est = Estimates(stamp_ns, self.axes, ident.arx.copy(), ident.mass_kg.copy(), ident.friction_Nspm.copy(),
                        ident.stiffness_Npm.copy(), ident.converged.copy(), self.run_id)
        self.pub.publish_view(est, lambda: est.to_msg(intra.reusable(self.pub, self._msg)))


def main(args: list[str] | None = None) -> int:
    return run_nodes([IdentifierNode], args)


if __name__ == '__main__':
    raise SystemExit(main())

"""The drive side's pure parts (:mod:`pmlsm_sim.drive_side`): the fault log and the
deadline record against hand-derived values, and the simulated cabinet as a ``Drives``."""
from __future__ import annotations

import inspect

import numpy as np
import pytest

from pmlsm_msgs_py.contract.views import ERROR, OK
from pmlsm_sim.cabinet import cabinet_from, declarations
from pmlsm_sim.drive_side.deadlines import DeadlineRecord
from pmlsm_sim.drive_side.faults import FaultLog
from pmlsm_sim.drive_side.interface import Drives


def test_fault_log_records_reports_and_clears():
    log = FaultLog(['axis1', 'axis2', 'axis3'], 1e-3)
    event = log.record(1, 'watchdog', 250, 'no valid command', 240, 10, 0.125)
    assert event == {'axis': 'axis2', 'code': 'watchdog', 'sample': 250, 't_s': 0.25, 'last_valid_sample': 240,
                     'detection_samples': 10, 'velocity_mps': 0.125, 'message': 'no valid command'}
    log.record(1, 'overcurrent', 400, 'trip', 399, 0, 0.0)       # a second fault of the same axis
    assert log.latched_at(1) == 400 and log.latched_at(0) == -1
    log.foreign[2] = True
    faulted = np.array([False, True, False])
    axes = log.axis_faults(faulted, 410, lambda: 'writer w')
    assert [(a.axis, a.level, a.code) for a in axes] == [('axis1', OK, ''), ('axis2', ERROR, 'overcurrent'),
                                                         ('axis3', ERROR, 'foreign_writer')]
    assert axes[1].sample == 400 and axes[2].sample == 410 and axes[2].message == 'writer w'
    assert log.clear(faulted) == ['axis2', 'axis3']               # the drive fault and the foreign mark
    assert log.codes == ['', '', ''] and not log.foreign.any()
    assert [a.level for a in log.axis_faults(np.zeros(3, dtype=bool), 420, lambda: '')] == [OK] * 3
    assert len(log.events) == 2                                   # the history stays for the summary
    emcy = log.record(0, 'drive_fault', 500, 'EMCY 0x2310 from node 1', 499, 0, 0.0, emcy_code='0x2310')
    assert emcy['emcy_code'] == '0x2310' and log.events[-1] is emcy   # what the drive said, in the summary


def test_deadline_record_counts_by_hand():
    rec = DeadlineRecord(n_samples=10, n_axes=2, realtime=True)
    for missed in (False, True, True, False, True):
        rec.deadline(missed)
    rec.overrun()                                  # a period with no tick: a miss, the run grows to 2
    assert (rec.deadline_misses, rec.misses_in_a_row_max, rec.overrun_periods) == (4, 2, 1)
    for ns in (100_000, 300_000, 200_000):
        rec.latency(ns)
    rec.held(3, True)
    rec.held(1, False)
    for t in (0, 1_000_000, 2_000_000, 3_500_000):
        rec.tick(t)
    figures = rec.figures(ticks=8, period_ns=1_000_000)
    assert figures['deadline_miss_ratio'] == 0.5
    # sorted 100, 200, 300 us: p99 at rank 0.99 x 2 = 1.98, so 200 + 0.98 x 100 (linear, numpy's)
    assert figures['latency_us'] == {'p50': 200.0, 'p99': pytest.approx(298.0), 'max': 300.0}
    assert (figures['max_command_age_samples'], figures['coasting_ticks'], figures['timer_ticks']) == (3, 1, 4)


def test_deadline_record_is_bounded_and_empty_outside_real_time():
    rec = DeadlineRecord(n_samples=2, n_axes=1, realtime=True)
    for ns in range(5):
        rec.latency(ns)                            # room for 2: the rest are not kept, nothing grows
        rec.tick(ns)
    assert rec.latency_count == 2 and rec.timer_ticks == 5 and rec.tick_ns.tolist() == [0, 1]
    lockstep = DeadlineRecord(n_samples=1000, n_axes=3, realtime=False)
    lockstep.latency(5)
    assert lockstep.latency_ns.size == 0 and lockstep.figures(0, 1_000_000)['latency_us']['p50'] is None


def test_simulated_drives_offer_what_the_drive_side_needs():
    """Every member of the ``Drives`` protocol exists on the simulated cabinet, with the
    protocol's parameters (a bridge to real drives offers the same)."""
    axes = ['axis1', 'axis2', 'axis3']
    values = {name: default for name, (default, _) in declarations(axes).items()}
    drives = cabinet_from(axes, values).drives(10, 1e-3)
    members = {name for name in vars(Drives) if not name.startswith('_')} | set(Drives.__annotations__)
    assert {'measure', 'apply', 'fault', 'reset_faults', 'bring_to_rest', 'faulted', 'trips'} <= members
    for name in members:
        assert hasattr(drives, name), name
        if callable(getattr(Drives, name, None)):
            want = list(inspect.signature(getattr(Drives, name)).parameters)
            assert list(inspect.signature(getattr(type(drives), name)).parameters)[:len(want)] == want, name

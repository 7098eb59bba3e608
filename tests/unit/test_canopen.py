"""Issue 30: the CiA 402 drives over CANopen (:mod:`pmlsm_sim.canopen`), the bridge's drives
against simulated drives on python-can's virtual bus in the test process: the shipped EDS,
the scaling, the power state machine and its refusals, the process data against the plant
stepped directly, and each way a drive can fail (EMCY, no answer, lost heartbeat, a mode it
refuses, a node id that does not answer, malformed frames)."""
from __future__ import annotations

import itertools
import struct
import time

import canopen
import numpy as np
import pytest
from canopen.profiles.p402 import State402

from pmlsm_sim.cabinet import cabinet_from, declarations
from pmlsm_sim.canopen import objects as obj
from pmlsm_sim.canopen.bridge import CanopenDrives, DriveBridgeError
from pmlsm_sim.canopen.simulated import SimulatedCanopenCabinet, statusword_of

AXES = ['axis1', 'axis2', 'axis3']
_channels = itertools.count()


def wait_until(condition, timeout_s: float = 2.0) -> bool:
    """Poll ``condition`` until true or ``timeout_s`` (a message in flight on the bus's threads)."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.005)
    return True


def cabinet():
    """The cabinet a sim node has with no parameters (the paper's three motors)."""
    values = {name: default for name, (default, _) in declarations(AXES).items()}
    return cabinet_from(AXES, values)


class Bus:
    """Simulated drives and the bridge's drives on a virtual channel of the test's own."""

    def __init__(self, n_samples: int = 400, node_ids=(1, 2, 3), bridge_ids=None, heartbeat_ms: int = 0,
                 **sim_kwargs) -> None:
        self.channel = f'pmlsm-test-{next(_channels)}-{time.monotonic_ns()}'
        cab = cabinet()
        self.plant = cab.drives(n_samples, 1e-3)
        self.reference = cab.drives(n_samples, 1e-3)      # the plant stepped directly, for comparison
        self.rated = [m.peak_force_N / 3 for m in cab.motors]
        self.sim_net = canopen.Network().connect(interface='virtual', channel=self.channel)
        self.net = canopen.Network().connect(interface='virtual', channel=self.channel)
        self.sim = SimulatedCanopenCabinet(self.plant, list(node_ids), self.rated, self.sim_net, **sim_kwargs)
        # As the bridge node builds them: the simulated drives' frames delivered by the sample.
        self.drives = CanopenDrives(self.net, list(bridge_ids or node_ids), 1e-3, answer_timeout_s=0.5,
                                    heartbeat_ms=heartbeat_ms, peers=[self.sim_net])

    def close(self) -> None:
        self.net.disconnect()
        self.sim_net.disconnect()


@pytest.fixture
def bus():
    made = []

    def make(**kwargs) -> Bus:
        made.append(Bus(**kwargs))
        return made[-1]
    yield make
    for b in made:
        b.close()


def test_the_shipped_eds_is_the_declared_dictionary():
    shipped = canopen.import_od(str(obj.EDS_PATH), 5)
    declared = obj.dictionary()
    for spec in obj.OBJECTS:
        subs = spec.subs or ((0, spec.name, spec.data_type, spec.access, spec.default),)
        for sub, name, data_type, access, default in subs:
            got = shipped[spec.index] if not spec.subs else shipped[spec.index][sub]
            want = declared[spec.index] if not spec.subs else declared[spec.index][sub]
            assert (got.name, got.data_type, got.access_type) == (name, data_type, access), hex(spec.index)
            offset = 5 if isinstance(default, str) else 0          # $NODEID+... for node 5
            assert got.default == want.default + offset, (hex(spec.index), sub)
    assert shipped[obj.SUPPORTED_MODES].default == 1 << 9 and shipped[obj.DEVICE_TYPE].default & 0xFFFF == 402


def test_scaling_by_hand():
    s = obj.DriveScaling(rated_force_N=192.0, force_constant_NpA=48.0, increment_m=1e-6)
    assert s.permille(1.0) == 250                 # 48 N of 192 N
    assert s.permille(0.0021) == 1 and s.permille(0.0019) == 0     # 0.52 and 0.475 per mille, rounded
    assert s.current_A(250) == pytest.approx(1.0)
    assert s.permille(1e9) == 32767 and s.permille(float('nan')) == 0
    assert s.position_m(-1234) == pytest.approx(-1.234e-3)


def test_configure_enables_every_drive_and_the_process_data_follow_the_plant(bus):
    b = bus()
    b.drives.configure()
    assert b.sim.states == ['OPERATION ENABLED'] * 3 and b.sim.mode == [obj.CST_MODE] * 3
    assert [n.state for n in b.drives.nodes] == ['OPERATION ENABLED'] * 3
    b.drives.measure()
    b.reference.measure()
    worst = 0.0
    for k in range(300):
        iq = np.array([0.6, -0.4, 0.3]) * np.sin(0.02 * k)
        b.drives.apply(iq)
        quantized = np.array([s.current_A(s.permille(x)) for s, x in zip(b.drives.scaling, iq)])
        b.reference.apply(quantized)
        y, v, f = b.drives.measure()
        y_ref, v_ref, _ = b.reference.measure()
        worst = max(worst, float(np.abs(y - y_ref).max()))
        assert np.array_equal(v, v_ref)
    assert worst == 0.0 and np.abs(y).max() > 1e-3          # the movers moved, bit for bit the plant's
    assert b.sim.syncs == 300 and b.drives.trips == []
    np.testing.assert_allclose(b.drives.applied_iq_A, quantized, atol=1e-12)


def test_a_drive_applies_no_torque_unless_operation_is_enabled(bus):
    b = bus()
    b.drives.configure()
    with b.drives.receiving():
        b.drives.nodes[1].state = 'SWITCHED ON'        # disable operation on axis2 only
    assert b.sim.states[1] == 'SWITCHED ON'
    b.drives.measure()
    for _ in range(50):
        b.drives.apply(np.array([1.0, 1.0, 1.0]))
    y, _, _ = b.drives.measure()
    assert y[1] == 0.0 and y[0] > 0 and y[2] > 0
    assert b.drives.applied_iq_A[1] == 0.0            # torque actual 0 while switched on
    # the bridge saw it leave OPERATION ENABLED (as STO or undervoltage would) and stopped taking it
    assert [(t['axis'], t['code']) for t in b.drives.trips] == [(1, 'drive_disabled')] and b.drives.faulted[1]


def test_quick_stop_ramps_and_enable_operation_releases(bus):
    b = bus(n_samples=2000)
    b.drives.configure()
    b.drives.measure()
    for _ in range(200):
        b.drives.apply(np.array([1.0, 0.0, 0.0]))
        b.drives.measure()
    moving = b.drives.velocity_mps[0]
    new = b.drives.fault(np.array([True, False, False]))    # taken by the drive with the next sample's frames
    assert new.tolist() == [True, False, False]
    b.drives.apply(np.array([1.0, 0.0, 0.0]))
    assert b.sim.states[0] == 'QUICK STOP ACTIVE'
    for _ in range(400):
        b.drives.apply(np.array([1.0, 0.0, 0.0]))
        b.drives.measure()
    assert moving > 0.05 and abs(b.drives.velocity_mps[0]) < 1e-3        # stopped on the drive's ramp
    assert b.drives.reset_faults().tolist() == [True, False, False]
    assert b.sim.states[0] == 'OPERATION ENABLED' and not b.drives.faulted.any()


def test_a_trip_is_a_fault_with_the_drives_emcy_code_and_fault_reset_clears_it(bus):
    b = bus(n_samples=3000)
    b.drives.configure()
    b.drives.measure()
    for _ in range(2500):                 # full thrust on axis1 until it can no longer stop inside its limits
        b.drives.apply(np.array([12.0, 0.0, 0.0]))
        b.drives.measure()
        if b.drives.trips:
            break
    trip, own = b.drives.trips[0], b.plant.trips[0]          # the bridge's view, the drive's own trip
    assert own['axis'] == 0 and own['code'] in ('overspeed', 'position_limit'), own
    code = obj.EMCY_CODES[own['code']]
    assert trip['axis'] == 0 and trip['code'] == 'drive_fault' and trip['detail'] == {'emcy_code': f'0x{code:04X}'}
    assert b.drives.faulted[0] and b.sim.states[0] == 'FAULT'
    with b.drives.receiving():
        assert b.drives.nodes[0].sdo[obj.ERROR_CODE].raw == code
    for _ in range(600):
        b.drives.apply(np.zeros(3))
        b.drives.measure()
    b.drives.reset_faults()
    with b.drives.receiving():
        assert b.sim.states[0] == 'OPERATION ENABLED' and b.drives.nodes[0].sdo[obj.ERROR_CODE].raw == 0


def test_a_drive_that_stops_answering_trips_and_a_lost_heartbeat_trips(bus):
    b = bus(heartbeat_ms=20)
    b.drives.configure()
    b.drives.answer_timeout_s = 0.05
    b.drives.measure()
    b.drives.apply(np.zeros(3))
    assert b.drives.trips == []
    b.net.unsubscribe(0x180 + 2)                      # axis2's TPDO1 no longer reaches the bridge
    b.drives.apply(np.zeros(3))
    assert [(t['axis'], t['code']) for t in b.drives.trips] == [(1, 'no_answer')]
    start = time.monotonic()
    for _ in range(5):
        b.drives.apply(np.zeros(3))                   # the silent drive is not waited for again
    assert time.monotonic() - start < 0.25 and len(b.drives.trips) == 1
    b.sim.nodes[2].nmt.stop_heartbeat()               # axis3 goes silent on the heartbeat
    start = time.monotonic()
    while (2, 'heartbeat_lost') not in [(t['axis'], t['code']) for t in b.drives.trips]:
        assert time.monotonic() - start < 2.0, b.drives.trips
        b.drives.apply(np.zeros(3))                   # the samples go on, about one a millisecond
        time.sleep(0.001)
    assert time.monotonic() - start >= 0.04           # three periods of 20 ms from its last beat, at least
    b.drives.apply(np.zeros(3))                       # the quick stop reaches the drive with the next sample
    assert b.sim.states[2] == 'QUICK STOP ACTIVE'     # the bridge quick-stopped it


def test_a_drive_that_refuses_the_torque_mode_fails_the_configure_and_nothing_is_enabled(bus):
    csp_only = 1 << 7                                  # cyclic synchronous position only
    b = bus(supported_modes=[1 << 9, csp_only, 1 << 9])
    with pytest.raises(DriveBridgeError, match=r'node 2: refused modes of operation 0x6060 := 10'):
        b.drives.configure()
    assert 'OPERATION ENABLED' not in b.sim.states and b.sim.syncs == 0


def test_a_drive_that_will_not_enable_fails_the_configure_and_the_others_are_disabled_again(bus):
    b = bus()
    b.sim._on_controlword = lambda i, word, on=b.sim._on_controlword: None if i == 2 else on(i, word)
    with pytest.raises(DriveBridgeError, match=r'CANopen node 3: not enabled'):
        b.drives.configure()                          # nodes 1 and 2 were enabled before node 3 failed
    assert wait_until(lambda: b.sim.states[:2] == ['SWITCH ON DISABLED'] * 2), b.sim.states
    assert b.sim.syncs == 0 and b.sim.target == [0, 0, 0]


def test_a_node_id_that_does_not_answer_is_named_and_nothing_moves(bus):
    b = bus(bridge_ids=[1, 2, 9])
    with pytest.raises(DriveBridgeError, match=r'CANopen node 9: no answer to an SDO read of 0x1000'):
        b.drives.configure()
    assert 'OPERATION ENABLED' not in b.sim.states and b.sim.syncs == 0


def test_malformed_and_unknown_frames_change_nothing(bus):
    """A frame of a drive's TPDO1 of another length, and frames of ids nobody uses, between two
    samples: the bridge counts the first, ignores the others, and the next sample reads what
    the drives sent."""
    b = bus()
    b.drives.configure()
    b.drives.measure()
    b.drives.apply(np.array([0.5, 0.5, 0.5]))
    stray = canopen.Network().connect(interface='virtual', channel=b.channel)
    try:
        stray.send_message(0x181, b'\x01\x02')           # axis1's TPDO1 COB-ID, too short
        stray.send_message(0x5FF, b'\xff' * 8)           # nobody's
        stray.send_message(0x7E5, b'\x00')               # an LSS id
    finally:
        stray.disconnect()
    b.drives.apply(np.array([0.5, 0.5, 0.5]))
    y, _, _ = b.drives.measure()
    sent = [struct.unpack('<i', node.data_store[obj.POSITION_ACTUAL][0])[0] for node in b.sim.nodes]
    assert b.drives.malformed_frames == 1 and b.drives.trips == [] and b.sim.syncs == 2
    assert y.tolist() == [s.position_m(c) for s, c in zip(b.drives.scaling, sent)] and y.min() > 0


def test_the_bridges_drives_offer_what_the_drive_side_needs(bus):
    from pmlsm_sim.drive_side.interface import Drives
    drives = bus().drives
    for name in {n for n in vars(Drives) if not n.startswith('_')} | set(Drives.__annotations__):
        assert hasattr(drives, name), name


def test_the_statusword_of_each_state_decodes_to_it():
    for state in ('SWITCH ON DISABLED', 'READY TO SWITCH ON', 'SWITCHED ON', 'OPERATION ENABLED',
                  'QUICK STOP ACTIVE', 'FAULT'):
        word = statusword_of(state)
        decoded = [s for s, (mask, bits) in State402.SW_MASK.items() if word & mask == bits]
        assert decoded == [state], (state, hex(word), decoded)

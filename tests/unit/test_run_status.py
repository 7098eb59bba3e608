"""What a finished graph run came to (pmlsm_sim.bench.results.run_status) and the exit
status pmlsm launch gives it: a run that ends held, hijacked or uncoupled is not "ok"."""
from __future__ import annotations

from pmlsm_sim.bench.results import EXIT_STATUS, run_status

CLEAN = {'faults': [], 'holds': [], 'coordinator_lost': {'axis1': [], 'axis2': []}, 'identifier_lost': [],
         'foreign_writers': {}}


def test_a_clean_run_is_ok_and_exits_0():
    assert run_status(CLEAN) == ('ok', [])
    assert run_status({}) == ('ok', [])
    assert EXIT_STATUS['ok'] == 0


def test_a_hold_to_the_end_is_held_with_its_reason_and_sample():
    doc = dict(CLEAN, holds=[{'sample': 2403, 'because': ['foreign_writer from axis1']}])
    status, reasons = run_status(doc)
    assert status == 'held'
    assert reasons == ['every axis held from sample 2404 (foreign_writer from axis1) to the end']
    assert EXIT_STATUS['held'] not in (0, 1, 2)


def test_a_released_hold_a_drive_fault_an_uncoupled_axis_and_a_foreign_writer_degrade_the_run():
    doc = dict(CLEAN, holds=[{'sample': 99, 'because': ['sim: axis2 watchdog'], 'released_at_sample': 400}],
               faults=[{'source': 'sim', 'axis': 'axis2', 'code': 'watchdog', 'sample': 98}],
               coordinator_lost={'axis1': [{'sample': 1500}], 'axis2': []},
               identifier_lost=[{'lost_at_sample': 1200}],
               foreign_writers={'sim': [{'topic': '/pmlsm/axis1/current_command', 'endpoints': ['/x (gid 01)']}]})
    status, reasons = run_status(doc)
    assert status == 'degraded'
    assert reasons == ['every axis held from sample 100 (sim: axis2 watchdog), released at sample 400',
                       'sim: axis2 watchdog at sample 98',
                       'axis1: coordinator lost at sample 1500, went on uncoupled',
                       'coordinator: identifier lost at sample 1200',
                       'sim: foreign writer on /pmlsm/axis1/current_command: /x (gid 01)']
    assert EXIT_STATUS['degraded'] not in (0, 1, 2, EXIT_STATUS['held'])


def test_held_wins_over_degraded_and_keeps_every_reason():
    doc = dict(CLEAN, holds=[{'sample': 10, 'because': ['axis3: following_error']}],
               faults=[{'source': 'axis3', 'axis': 'axis3', 'code': 'following_error', 'sample': 9}])
    status, reasons = run_status(doc, died={'identifier': -9})
    assert status == 'held'
    assert reasons[0].endswith('to the end') and 'identifier exited with status -9 during the run' in reasons
    assert len(reasons) == 3


def test_writers_refused_per_message_degrade_the_run_with_their_counts():
    """A composed run refuses another process's messages of its own topics before any node
    (intra.IntraProcessBus.close_to_outside_writers): nobody is held, but the run says so,
    with the count; a writer gone before its node was named is still counted."""
    doc = dict(CLEAN, foreign_writers={'sim': [{'topic': '/pmlsm/axis1/current_command',
                                                'endpoints': ['/hijacker (gid 01)'], 'refused_per_message': True}]},
               refused_from_outside={'sim': {'/pmlsm/axis1/current_command': 200},
                                     'axis2': {'/pmlsm/setpoint': 7}})
    status, reasons = run_status(doc)
    assert status == 'degraded'
    assert reasons == ['sim: foreign writer on /pmlsm/axis1/current_command: /hijacker (gid 01) (its messages '
                       'refused: 200 here)',
                       'axis2: 7 message(s) of another process refused on /pmlsm/setpoint']

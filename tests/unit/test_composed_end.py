"""When the composed process ends its run (pmlsm_sim.composed.RunEnd), with stand-in nodes
and a hand-driven clock."""
from __future__ import annotations

from pmlsm_sim.composed import RunEnd


class Node:
    def __init__(self) -> None:
        self.finished = False
        self.logged: list[str] = []

    def get_logger(self):
        return self

    def error(self, line: str) -> None:
        self.logged.append(line)

    def unfinished_reason(self, waited_s: float) -> str:
        return f'not finished {waited_s:g} s after the sim'


NAMES = ['sim', 'axis1', 'identifier', 'coordinator']


def _graph():
    now = [100.0]
    nodes = [Node() for _ in NAMES]
    return RunEnd(NAMES, grace_s=10.0, clock=lambda: now[0]), nodes, now


def test_the_run_ends_when_the_sim_and_the_coordinator_have_finished():
    done, nodes, _ = _graph()
    assert not done(nodes)
    nodes[0].finished = True
    assert not done(nodes)
    nodes[3].finished = True
    assert done(nodes) and nodes[3].logged == []


def test_a_coordinator_that_does_not_finish_is_given_up_after_the_grace_and_says_why():
    done, nodes, now = _graph()
    nodes[0].finished = True
    assert not done(nodes)                  # the grace starts when the sim is seen finished
    now[0] += 9.9
    assert not done(nodes) and nodes[3].logged == []
    now[0] += 0.2
    assert done(nodes)
    assert nodes[3].logged == ['not finished 10 s after the sim']


def test_no_grace_before_the_sim_has_finished_and_none_without_a_coordinator_here():
    done, nodes, now = _graph()
    now[0] += 1000.0
    assert not done(nodes)                  # the sim still runs: no time limit here
    alone = RunEnd(['sim', 'axis1'], clock=lambda: now[0])
    sim, axis = Node(), Node()
    assert not alone([sim, axis])
    sim.finished = True
    assert alone([sim, axis])
    assert not RunEnd(['axis1'])([Node()])  # neither runs here: the other processes decide


def test_the_coordinator_says_how_far_it_got_when_it_is_given_up(context):
    from pmlsm_coordinator.coordinator_node import CoordinatorNode
    node = CoordinatorNode('coordinator', context=context)
    try:
        line = node.unfinished_reason(10.0)
    finally:
        node.destroy_node()
    assert line.startswith('not finished 10 s after the sim: newest drive state ')
    assert 'newest estimates none' in line and 'identifier lost: False' in line and line.endswith('stopping')

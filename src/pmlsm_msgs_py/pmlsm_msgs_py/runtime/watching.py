"""What a node watches while it runs: the first sample's gate (publish only once every
reader has matched) and the writer check (only the run's own writers reach the loop)."""
from __future__ import annotations

import time
from collections.abc import Callable, Sequence

from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from pmlsm_msgs_py.core.protocol import START_MATCH_S
from pmlsm_msgs_py.runtime import intra, writers

def wall_timer(node: Node, period_s: float, callback: Callable[[], None]):
    """A timer on the steady (wall) clock, whatever ``use_sim_time`` says: for time-outs that
    must fire while sim time stands still (lockstep waits)."""
    return node.create_timer(period_s, callback, clock=Clock(clock_type=ClockType.STEADY_TIME))


class FirstSampleGate:
    """Lockstep start-up across hosts: hold a node's answer to the first sample until its
    writer on ``topic`` has matched every reader discovered there (and at least
    ``at_least``), for at most ``wait_s`` (then go on and log it). ``matched`` returns how
    many readers the writer has matched (its publisher's ``get_subscription_count``).

    The sim starts once it has *discovered* every reader and writer, which across hosts can
    come before a writer has matched its readers; a message of sample 0 sent then is lost
    (volatile QoS) and the lockstep time-outs fire. :meth:`open` is polled by the node (its
    20 ms wait timer) while it holds the sample.

    The readers waited for are those discovered at the first poll (the graph's, started
    before motion): a reader that comes later (a viewer, ``ros2 topic echo``) is not waited
    for. Counted at every poll, a viewer discovered while the gate waited for a slow match
    kept the first setpoint back until it matched too, up to ``wait_s``, and an axis took the
    coordinator for lost."""

    def __init__(self, node: Node, matched: Callable[[], int], topic: str, at_least: int = 1,
                 wait_s: float | None = None) -> None:
        wait_s = START_MATCH_S if wait_s is None else wait_s
        self.node, self.matched, self.topic = node, matched, topic
        self.at_least, self.wait_s = at_least, wait_s
        self.passed = False
        self._since: float | None = None
        self._need: int | None = None

    def open(self) -> bool:
        """Whether the first sample may go now (True from then on)."""
        if self.passed:
            return True
        if self._need is None:
            self._need = max(self.at_least, self.node.count_subscribers(self.topic))
        need = self._need
        matched = self.matched()
        now = time.monotonic()
        self._since = self._since if self._since is not None else now
        if matched < need and now - self._since < self.wait_s:
            return False
        if matched < need:
            self.node.get_logger().warning(f'{self.topic}: the writer matched {matched} of {need} readers within '
                                           f'{self.wait_s} s; sending the first sample anyway')
        self.passed = True
        return True


class WriterWatch:
    """One writer per control topic: every ``period_s`` of wall time, count the writers of each
    of ``topics`` (the control topics a node reads); a second one (another run on the same
    domain, a stray tool, a misconfigured bridge) latches :attr:`foreign` and calls
    ``on_foreign(topic, endpoints)`` once, naming the writers that came after the first.

    The latch is cleared by :meth:`reset`, which refuses while the second writer is still
    there; with ``on_clear`` it clears itself once the second writer has gone, and calls it
    (for a node that only reports and has no reset service of its own).

    A topic whose messages are judged one by one before any callback (the composed graph's,
    whose every writer is in its process: :meth:`intra.IntraProcessBus.refuses_outside`; a
    node process's, which takes only the run's announced writers: :mod:`pmlsm_msgs_py.runtime.writers`)
    records a writer it refuses (:attr:`events`, with ``refused_per_message``) and logs it
    once, but latches nothing: nothing it sent was applied, and the run goes on with its own
    writers' messages. Two admitted writers on one such topic are latched as above."""

    def __init__(self, node: Node, topics: Sequence[str], on_foreign: Callable[[str, list[str]], None],
                 period_s: float = 0.25, on_clear: Callable[[], None] | None = None) -> None:
        self.node, self.topics, self.on_foreign, self.on_clear = node, list(topics), on_foreign, on_clear
        self.foreign: dict | None = None          # {'topic', 'endpoints'} while latched
        self.events: list[dict] = []              # every detection, for the summary
        self._first: dict[str, bytes] = {}        # topic -> gid of its writer while it was alone
        self._refused: dict[str, set[bytes]] = {}   # closed topic -> the other writers recorded
        self.timer = wall_timer(node, period_s, self.check)

    @staticmethod
    def _name(info: object) -> str:
        ns = info.node_namespace.rstrip('/')
        gid = bytes(info.endpoint_gid).hex()[:16]
        return f'{ns}/{info.node_name} (gid {gid})'

    def writers(self, topic: str) -> list:
        return self.node.get_publishers_info_by_topic(topic)

    UNKNOWN = '_NODE_NAME_UNKNOWN_'     # what the graph says of a writer whose node is not known yet

    def check(self) -> None:
        if self.foreign is not None and self.on_clear is not None and self.reset():
            self.on_clear()
        if self.foreign is not None and any(self.UNKNOWN in e for e in self.foreign['endpoints']):
            self._name_again()
        for topic in self.topics:
            if self.node.count_publishers(topic) <= 1:
                if topic not in self._first:
                    infos = self.writers(topic)
                    if len(infos) == 1:
                        self._first[topic] = bytes(infos[0].endpoint_gid)
                continue
            bus = intra.bus_for(self.node.context)
            if bus is not None and bus.refuses_outside(topic):
                self._record_refused(topic, lambda gid, name, t=topic: bus.is_local(gid, name, t),
                                     'every writer of the topic is in this process')
                continue
            judge = writers.judges(self.node, topic)
            if judge is not None:
                self._record_refused(topic, lambda gid, _name, j=judge: j.admits(gid),
                                     "it is not one of the run's announced writers")
                if sum(judge.admits(bytes(i.endpoint_gid)) for i in self.writers(topic)) <= 1:
                    continue
                # Two admitted writers of a one-writer topic (a gid is not authenticated: a
                # forged participant prefix): latched below, as without the judge.
            if self.foreign is not None:
                continue
            infos = self.writers(topic)
            first = self._first.get(topic)
            others = [self._name(i) for i in infos if bytes(i.endpoint_gid) != first]
            if len(infos) <= 1 or not others:
                continue
            self.foreign = {'topic': topic, 'endpoints': others}
            self.events.append({'topic': topic, 'endpoints': others, 'writers': len(infos)})
            self.on_foreign(topic, others)

    def _record_refused(self, topic: str, is_own: Callable[[bytes, str], bool], why: str) -> None:
        """A foreign writer on a topic whose messages are judged one by one (``is_own(gid,
        node name)``: the composed graph's :meth:`intra.IntraProcessBus.is_local`, which tells
        this process's writers by their participant, so a namesake of a local node counts
        too; or the run's writers of :mod:`pmlsm_msgs_py.runtime.writers`): recorded once per writer."""
        seen = self._refused.setdefault(topic, set())
        infos = self.writers(topic)
        new = [i for i in infos if bytes(i.endpoint_gid) not in seen and self.UNKNOWN not in i.node_name
               and not is_own(bytes(i.endpoint_gid), f'{i.node_namespace.rstrip("/")}/{i.node_name}')]
        if not new:
            return
        seen.update(bytes(i.endpoint_gid) for i in new)
        names = [self._name(i) for i in new]
        self.events.append({'topic': topic, 'endpoints': names, 'writers': len(infos), 'refused_per_message': True})
        self.node.get_logger().warning(f'foreign writer on {topic}: {", ".join(names)}; its messages are refused '
                                       f'({why})')

    def _name_again(self) -> None:
        """The foreign writer was seen before its node's name: report it again once named."""
        topic = self.foreign['topic']
        first = self._first.get(topic)
        others = [self._name(i) for i in self.writers(topic) if bytes(i.endpoint_gid) != first]
        if others and others != self.foreign['endpoints'] and not any(self.UNKNOWN in e for e in others):
            self.foreign['endpoints'] = others
            self.events[-1]['endpoints'] = others
            self.on_foreign(topic, others)

    def describe(self) -> str:
        if self.foreign is None:
            return 'one writer per topic'
        return f'foreign writer on {self.foreign["topic"]}: {", ".join(self.foreign["endpoints"])}'

    def reset(self) -> bool:
        """Clear the latch unless a second writer is still there (then False)."""
        if self.foreign is None:
            return True
        if self.node.count_publishers(self.foreign['topic']) > 1:
            return False
        self.foreign = None
        return True

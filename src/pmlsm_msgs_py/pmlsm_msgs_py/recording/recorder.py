"""``recorder``: record ROS 2 topics into a rosbag2-compatible MCAP bag (no rosbag2 needed).

Usage::

    recorder -o runs/bag1                      # every topic it discovers
    recorder -o runs/bag1 /pmlsm/drive/state /clock
    recorder --ros-args -p output:=runs/bag1 -p "topics:=['/pmlsm/drive/state']"

The :class:`BagRecorder` node subscribes with ``raw=True`` so it receives the CDR bytes as
they came off the wire and stores them unchanged (:mod:`pmlsm_msgs_py.recording.bag` writes the bag).
Per message it stores the log time = receive time on the node clock, ns (the system clock,
or /clock when ``use_sim_time`` is true) and the publish time = the publisher's DDS source
timestamp, ns. Topics (all of them, or the listed ones) are looked for every
``discovery_period`` seconds; a topic is subscribed once it has a publisher, with the QoS that
connects to all its publishers (reliable only if every publisher is reliable, transient local
only if every publisher is; as rosbag2 does) and those publishers' QoS profiles are stored
as the topic's ``offered_qos_profiles``.

SIGINT or SIGTERM close the bag properly (last chunk, summary, index, metadata.yaml), print
the per-topic counts and exit 0. A SIGKILL loses at most the chunk in progress (see
:mod:`pmlsm_msgs_py.recording.bag`; :func:`pmlsm_msgs_py.recording.bag.recover` repairs such a bag).
"""
from __future__ import annotations

import argparse
import datetime
import functools
import signal
import sys
import threading
import time
from contextlib import ExitStack
from typing import Sequence

import rclpy
from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.callback_groups import CallbackGroup
from rclpy.exceptions import InvalidHandle
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions

from pmlsm_msgs_py.core import dds_profiles
from pmlsm_msgs_py.recording.bag import BagError, qos_profiles_yaml, schema_text
from pmlsm_msgs_py.recording.writer_process import QueuedBag
from pmlsm_msgs_py.recording.types import RecorderError, adapt_qos_to_publishers, message_class, qos_to_dict

__all__ = ['BagRecorder', 'RecorderError', 'adapt_qos_to_publishers', 'message_class',
           'qos_to_dict', 'main']


#: Fast DDS profile of the recorder's readers: no limit on the samples they keep.
PROFILE = dds_profiles.RECORDER


#: Fast DDS profile of the graph's writers while an outside recorder records them: a
#: heartbeat every 10 ms, so that the sim's waits for the recorder's acknowledgements are short.
WRITER_PROFILE = dds_profiles.RECORDED_WRITERS


def recorded_writers_environment(env: dict[str, str]) -> dict[str, str]:
    """``env`` for a graph process that an outside recorder records: with
    :data:`WRITER_PROFILE`, unless ``env`` gives Fast DDS a profiles file of the user's own."""
    return dds_profiles.with_profile(env, WRITER_PROFILE)


def use_unbounded_readers() -> bool:
    """Make this process's DDS readers keep every sample until taken (:data:`PROFILE`),
    unless the user already gives Fast DDS a profiles file; call it before ``rclpy.init``.
    Returns whether the profile is in use."""
    return dds_profiles.use(PROFILE)


def _hidden(topic: str) -> bool:
    return any(part.startswith('_') for part in topic.split('/') if part)


def default_bag_name() -> str:
    """rosbag2's default bag directory name, ``rosbag2_YYYY_MM_DD-HH_MM_SS`` (local time)."""
    return datetime.datetime.now().strftime('rosbag2_%Y_%m_%d-%H_%M_%S')


class BagRecorder(Node):
    """A node recording topics into a :class:`~pmlsm_msgs_py.recording.bag.BagWriter` bag.

    Parameters (ROS; constructor arguments override them):

    * ``output`` (string): bag directory to create; '' = ``rosbag2_<date>-<time>`` in the cwd.
    * ``topics`` (string array): topics to record; empty = every topic discovered.
    * ``use_sim_time`` (bool, rclpy's own): stamp log times with /clock instead of the
      system clock.
    * ``discovery_period`` (double, s, default 0.5): how often the graph is looked at.
    * ``qos_depth`` (int, default 1000): history depth of best-effort subscriptions (reliable
      ones keep every sample until taken).
    * ``chunk_size`` (int, bytes, default 262144) and ``flush_interval`` (double, s, default
      1.0): chunking of the MCAP file (what a SIGKILL can lose at most).
    * ``compression`` (string, none | zstd | lz4, default none): chunk compression.
    * ``include_hidden`` (bool, default false): also record hidden topics (``/_x``) when
      recording all topics.
    """

    def __init__(self, output: str | None = None, topics: Sequence[str] | None = None, *,
                 node_name: str = 'bag_recorder', **node_kwargs):
        super().__init__(node_name, **node_kwargs)
        self.declare_parameter('output', '', ParameterDescriptor(
            type=ParameterType.PARAMETER_STRING, description='bag directory to create'))
        self.declare_parameter('topics', Parameter.Type.STRING_ARRAY, ParameterDescriptor(
            type=ParameterType.PARAMETER_STRING_ARRAY,
            description='topics to record; empty records every topic discovered'))
        self.declare_parameter('discovery_period', 0.5, ParameterDescriptor(
            type=ParameterType.PARAMETER_DOUBLE, description='graph polling period, s'))
        self.declare_parameter('qos_depth', 1000, ParameterDescriptor(
            type=ParameterType.PARAMETER_INTEGER,
            description='history depth of best-effort subscriptions (reliable ones keep every sample)'))
        self.declare_parameter('chunk_size', 256 * 1024, ParameterDescriptor(
            type=ParameterType.PARAMETER_INTEGER, description='MCAP chunk size, bytes'))
        self.declare_parameter('flush_interval', 0.25, ParameterDescriptor(
            type=ParameterType.PARAMETER_DOUBLE,
            description='close the chunk in progress after this long, s'))
        self.declare_parameter('compression', 'none', ParameterDescriptor(
            type=ParameterType.PARAMETER_STRING, description='none, zstd or lz4'))
        self.declare_parameter('include_hidden', False, ParameterDescriptor(
            type=ParameterType.PARAMETER_BOOL, description='record hidden topics too'))

        if output is None:
            output = self.get_parameter('output').value or ''
        if topics is None:
            try:
                topics = list(self.get_parameter('topics').value or [])
            except Exception:  # uninitialized statically typed parameter
                topics = []
        self.output = output or default_bag_name()
        self.requested_topics = [t if t.startswith('/') else '/' + t for t in topics]
        self._use_sim_time = bool(self.get_parameter('use_sim_time').value)
        self._depth = int(self.get_parameter('qos_depth').value)
        self._include_hidden = bool(self.get_parameter('include_hidden').value)
        try:
            self.bag = QueuedBag(
                self.output, chunk_size=int(self.get_parameter('chunk_size').value),
                compression=str(self.get_parameter('compression').value),
                flush_interval_s=float(self.get_parameter('flush_interval').value))
        except BagError as exc:
            raise RecorderError(str(exc)) from exc
        self._cpu_start_s = time.process_time()
        self.received: dict[str, int] = {t: 0 for t in self.requested_topics}
        self._recording_subs: dict[str, object] = {}
        self._describers: dict[str, object] = {}
        # The readers are taken by take_ready() (the recorder's main loop), not by the executor:
        # an executor turn rebuilds a wait set of every entity of the node (its parameter
        # services and timers too), which cost about 200-300 us of CPU per message, one message
        # a turn in a lockstep graph (measured 2026-12-17 and -18).
        self._readers_group = _TakenByTheReaderLoop()
        self._readers_changed = self.create_guard_condition(lambda: None, callback_group=self._readers_group)
        self._warned: set[str] = set()
        try:
            period = float(self.get_parameter('discovery_period').value)
            self._discovery_timer = self.create_timer(period, self.discover)
            what = ', '.join(self.requested_topics) if self.requested_topics else 'all topics'
            self.get_logger().info(f'recording {what} into {self.output}')
            self.discover()
        except BaseException:
            self.bag.close()
            raise

    # -- discovery ------------------------------------------------------------------------------

    def discover(self) -> None:
        """Subscribe to every wanted topic that now has a publisher and a known type."""
        if self.bag.closed:
            return
        for topic, types in self.get_topic_names_and_types():
            if topic in self._recording_subs:
                continue
            if self.requested_topics:
                if topic not in self.requested_topics:
                    continue
            elif _hidden(topic) and not self._include_hidden:
                continue
            if not types:
                continue
            if len(types) > 1 and topic not in self._warned:
                self._warned.add(topic)
                self.get_logger().warning(
                    f'{topic} has several types {types}; recording {types[0]}')
            self._subscribe(topic, types[0])

    def _subscribe(self, topic: str, type_name: str) -> None:
        publishers = self.get_publishers_info_by_topic(topic)
        if not publishers:
            return  # wait for a publisher: its QoS decides how to subscribe
        try:
            msg_type = message_class(type_name)
            qos_yaml = qos_profiles_yaml([qos_to_dict(p.qos_profile) for p in publishers])
            schema_text(type_name)            # its .msg tree is installed (else the writer would fail)
        except (RecorderError, BagError) as exc:
            if topic not in self._warned:
                self._warned.add(topic)
                self.get_logger().error(f'cannot record {topic}: {exc}')
            return
        qos = adapt_qos_to_publishers(publishers, self._depth, keep_all=True)

        def describe():
            return (type_name, qos_yaml)
        self._describers[topic] = describe       # before the reader: take_ready() lists the readers
        self._recording_subs[topic] = self.create_subscription(
            msg_type, topic, functools.partial(self._on_message, topic, describe), qos, raw=True,
            callback_group=self._readers_group)
        self._readers_changed.trigger()           # the reader loop waits on the new reader too
        self.received.setdefault(topic, 0)
        self.get_logger().info(f'subscribed to {topic} [{type_name}]')

    # -- messages -------------------------------------------------------------------------------

    def _on_message(self, topic: str, describe, data: bytes, info: dict) -> None:
        """Queue one raw message (a subscription's callback; :meth:`take_ready` takes them
        without the executor)."""
        if not self.bag.closed:
            self._queue(topic, describe, data, info)

    def take_ready(self, timeout_s: float) -> int:
        """Wait at most ``timeout_s`` for the recording readers alone (and a new reader being
        added), then take every message they hold; the number taken.

        Each message is queued for the writer thread with log time = node clock now and
        publish time = the source stamp (the CDR bytes are stored as they came, never
        deserialised)."""
        if self.bag.closed:
            time.sleep(timeout_s)
            return 0
        subs = list(self._recording_subs.items())
        ready = _wait_for(self.context, [sub for _, sub in subs], self._readers_changed, timeout_s)
        taken = 0
        for topic, sub in subs:
            if sub.handle.pointer not in ready:
                continue
            describe = self._describers[topic]
            while True:
                with sub.handle:
                    message = sub.handle.take_message(sub.msg_type, True)
                if message is None:
                    break
                self._queue(topic, describe, *message)
                taken += 1
        return taken

    def _queue(self, topic: str, describe, data: bytes, info: dict) -> None:
        log_time = self.get_clock().now().nanoseconds
        publish_time = info.get('source_timestamp') or log_time
        sequence = info.get('publication_sequence_number') or 0
        self.bag.put(topic, data, log_time, publish_time, sequence, describe)
        self.received[topic] = self.received.get(topic, 0) + 1

    # -- end ------------------------------------------------------------------------------------

    def close(self) -> dict[str, int]:
        """Finish the bag (idempotent); return the per-topic counts written."""
        for sub in self._recording_subs.values():
            self.destroy_subscription(sub)
        self._recording_subs.clear()
        return self.bag.close()

    def summary(self) -> str:
        """Per-topic received counts, one ``topic: N messages`` line each, and the CPU time
        the recorder's process spent per message (both threads)."""
        lines = [f'{topic}: {count} messages' for topic, count in sorted(self.received.items())]
        total = sum(self.received.values())
        cpu_us = (time.process_time() - self._cpu_start_s) * 1e6
        lines.append(f'total: {total} messages in {self.bag.bag.file_path}; CPU '
                     f'{cpu_us / total if total else 0.0:.1f} us per message ({cpu_us / 1e6:.2f} s)')
        return '\n'.join(lines)


def _parse_cli(argv: Sequence[str]) -> tuple[argparse.Namespace, list[str]]:
    parser = argparse.ArgumentParser(
        prog='recorder', description='Record ROS 2 topics into a rosbag2-compatible MCAP bag.')
    parser.add_argument('-o', '--output', default=None,
                        help='bag directory to create (default rosbag2_<date>-<time>)')
    parser.add_argument('topics', nargs='*', help='topics to record (default: all)')
    parser.add_argument('--chunk-size', type=int, default=None, help='MCAP chunk size, bytes')
    parser.add_argument('--compression', choices=['none', 'zstd', 'lz4'], default=None)
    parser.add_argument('--use-sim-time', action='store_true',
                        help='stamp log times with /clock')
    return parser.parse_args(argv)


def main(args: Sequence[str] | None = None) -> int:
    """Console entry point: ``recorder [-o DIR] [topics...] [--ros-args ...]``; returns 0."""
    argv = list(sys.argv[1:] if args is None else args)
    ros_args: list[str] = []
    if '--ros-args' in argv:
        i = argv.index('--ros-args')
        argv, ros_args = argv[:i], argv[i:]
    try:
        cli = _parse_cli(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    overrides = []
    if cli.chunk_size is not None:
        overrides.append(Parameter('chunk_size', Parameter.Type.INTEGER, cli.chunk_size))
    if cli.compression is not None:
        overrides.append(Parameter('compression', Parameter.Type.STRING, cli.compression))
    if cli.use_sim_time:
        overrides.append(Parameter('use_sim_time', Parameter.Type.BOOL, True))

    # SIGINT / SIGTERM only set a flag: the loop then drains what DDS already delivered and
    # the bag is closed in an orderly way (rclpy's own handlers would shut the context down
    # first, and the messages still queued in the subscriptions would be lost).
    stop = _StopFlag()
    unbounded = use_unbounded_readers()
    rclpy.init(args=['recorder', *ros_args], signal_handler_options=SignalHandlerOptions.NO)
    previous = {sig: signal.signal(sig, stop.set) for sig in (signal.SIGINT, signal.SIGTERM)}
    recorder: BagRecorder | None = None
    rc = 0
    try:
        recorder = BagRecorder(cli.output, cli.topics or None, parameter_overrides=overrides)
        if not unbounded:
            recorder.get_logger().warning('a Fast DDS profiles file of your own is in use: reliable topics are '
                                          'recorded with KEEP_ALL within its reader resource limits')
        # The executor (discovery timer, parameter services, /clock) runs in a thread of its
        # own; this thread takes the recorded messages (BagRecorder.take_ready).
        executor = SingleThreadedExecutor()
        executor.add_node(recorder)
        failure: list[BaseException] = []
        spinner = threading.Thread(target=_spin_until, args=(executor, stop, failure), name='recorder-executor',
                                   daemon=True)
        spinner.start()
        try:
            while rclpy.ok() and not stop.is_set and spinner.is_alive():
                if recorder.take_ready(0.1):
                    time.sleep(TAKE_PAUSE_S)    # let messages gather: one wait for several takes
            if rclpy.ok():
                _drain(recorder)
        finally:
            stop.is_set = True
            spinner.join(5.0)
        if failure:                               # discovery or a service failed: say so, and not 0
            print(f'recorder: its executor failed: {failure[0]!r}; the bag holds what came before',
                  file=sys.stderr)
            rc = 1
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RecorderError as exc:
        print(f'recorder: {exc}', file=sys.stderr)
        rc = 1
    finally:
        if recorder is not None:
            recorder.close()
            print(recorder.summary(), flush=True)
            recorder.destroy_node()
        rclpy.try_shutdown()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return rc


class _StopFlag:
    """Signal handler target: remembers that a stop was asked for."""

    def __init__(self) -> None:
        self.is_set = False

    def set(self, signum: int, _frame: object) -> None:  # noqa: A003
        self.is_set = True


#: After taking, the recorder's loop sleeps this long (s) before it waits again: its readers
#: keep every sample (KEEP_ALL) and acknowledge them on arrival, so no writer waits for it,
#: and one wait then serves several messages (a wait costs more than a take).
TAKE_PAUSE_S = 0.002


def _spin_until(executor: SingleThreadedExecutor, stop: _StopFlag, failure: list[BaseException]) -> None:
    """The recorder's executor thread; an exception ends it and is kept in ``failure``."""
    try:
        while rclpy.ok() and not stop.is_set:
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as exc:                      # noqa: BLE001 - reported by main()
        failure.append(exc)


def _drain(recorder: BagRecorder, quiet_s: float = 0.1, limit_s: float = 2.0) -> None:
    """Keep taking messages until none arrived for ``quiet_s`` s (at most ``limit_s`` s)."""
    deadline = time.monotonic() + limit_s
    quiet_since = time.monotonic()
    while time.monotonic() < deadline and rclpy.ok():
        if recorder.take_ready(0.02):
            quiet_since = time.monotonic()
        elif time.monotonic() - quiet_since >= quiet_s:
            return


class _TakenByTheReaderLoop(CallbackGroup):
    """A callback group that executors leave alone: :meth:`BagRecorder.take_ready` waits on
    and takes its subscriptions itself."""

    def can_execute(self, entity: object) -> bool:
        return False

    def beginning_execution(self, entity: object) -> bool:
        return False

    def ending_execution(self, entity: object) -> None:
        pass


def _wait_for(context, subscriptions: list, guard, timeout_s: float) -> set:
    """rcl's wait on these subscriptions and one guard condition; the pointers of the
    subscriptions that hold messages."""
    with ExitStack() as held:
        handles = []
        for sub in subscriptions:
            try:
                held.enter_context(sub.handle)
                handles.append(sub.handle)
            except InvalidHandle:                      # destroyed meanwhile (close)
                pass
        held.enter_context(guard.handle)
        held.enter_context(context.handle)
        wait_set = _rclpy.WaitSet(len(handles), 1, 0, 0, 0, 0, context.handle)
        wait_set.clear_entities()
        for handle in handles:
            wait_set.add_subscription(handle)
        wait_set.add_guard_condition(guard.handle)
        wait_set.wait(int(timeout_s * 1e9))
        return set(wait_set.get_ready_entities('subscription'))


if __name__ == '__main__':
    sys.exit(main())

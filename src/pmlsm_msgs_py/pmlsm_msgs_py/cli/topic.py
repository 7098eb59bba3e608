"""``pmlsm-topic`` (and ``pmlsm topic``): inspect ROS 2 topics without the ros2 CLI.

PyPI has no ros2cli wheels, so this is a small stand-in for ``ros2 topic``::

    pmlsm-topic list [-t]                                  topic names (and types)
    pmlsm-topic echo TOPIC [TYPE] [--once] [--count N]     messages as YAML, '---' after each
    pmlsm-topic hz TOPIC [--window N] [--duration S]       receive rate statistics
    pmlsm-topic info TOPIC [-v]                            type, publisher/subscription counts

Every command waits a bounded time for discovery or data (``--timeout`` / ``--spin-time``,
seconds) and returns 0 on success, 1 when the topic is not found or nothing arrived in
time, 2 on a usage error. ``echo`` and ``hz`` without a count or duration run until Ctrl-C,
which ends them with 0. The command's node is hidden (``_pmlsm_topic_<pid>``), runs in its
own rclpy Context and has no /rosout publisher, so it can be called from inside another
program (``main(argv)`` returns the exit code and never calls ``sys.exit``).

Every process that starts ROS nodes should run with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
and its own ROS_DOMAIN_ID (see the project's design notes). Where the environment sets no
discovery range, the command takes LOCALHOST itself, with the graph's loopback-UDP Fast DDS
profile (:func:`pmlsm_msgs_py.core.dds_profiles.on_this_host`), in this process's environment (a
program that calls ``main`` keeps them); a range that is set stays.
"""
from __future__ import annotations

import argparse
import array
import math
import os
import sys
import time
from collections import OrderedDict, deque
from typing import Callable, Sequence, TextIO

import rclpy
import yaml
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter

from pmlsm_msgs_py.core import dds_profiles
from pmlsm_msgs_py.core.errors import PmlsmError
from pmlsm_msgs_py.recording.types import RecorderError, adapt_qos_to_publishers, message_class

__all__ = ['main', 'message_to_yaml', 'TopicCliError', 'RateStats', 'rate_stats']

EXIT_OK = 0
EXIT_NOT_FOUND = 1
EXIT_USAGE = 2


class TopicCliError(PmlsmError, RuntimeError):
    """A topic command failed (topic not found, no message in time, bad type...)."""


# --------------------------------------------------------------------------------------------
# Message -> YAML (rosidl_runtime_py's message_to_yaml when installed, else the same rules)
# --------------------------------------------------------------------------------------------

def _convert_value(value: object, truncate_length: int | None, no_arr: bool, no_str: bool):
    if hasattr(value, 'get_fields_and_field_types'):
        return _message_to_ordereddict(value, truncate_length, no_arr, no_str)
    if isinstance(value, (bytes, bytearray)):
        value = list(value)
    if hasattr(value, 'tolist') and not isinstance(value, (str, int, float, bool)):
        value = value.tolist()  # numpy arrays and scalars
    if isinstance(value, array.array):
        value = value.tolist()
    if isinstance(value, str):
        if no_str:
            return '<string length: <%d>>' % len(value)
        if truncate_length is not None and len(value) > truncate_length:
            return value[:truncate_length] + '...'
        return value
    if isinstance(value, (list, tuple)):
        if no_arr:
            return '<sequence type: %s, length: %d>' % (
                type(value[0]).__name__ if value else 'unknown', len(value))
        items = list(value)
        truncated = truncate_length is not None and len(items) > truncate_length
        if truncated:
            items = items[:truncate_length]
        converted = [_convert_value(v, truncate_length, no_arr, no_str) for v in items]
        if truncated:
            converted.append('...')
        return converted
    return value


def _message_to_ordereddict(msg: object, truncate_length: int | None = None,
                            no_arr: bool = False, no_str: bool = False) -> OrderedDict:
    out: OrderedDict = OrderedDict()
    for name in msg.get_fields_and_field_types():
        out[name] = _convert_value(getattr(msg, name), truncate_length, no_arr, no_str)
    return out


def _own_message_to_yaml(msg: object, truncate_length: int | None = None, no_arr: bool = False,
                         no_str: bool = False, flow_style: bool = False) -> str:

    class _Dumper(yaml.SafeDumper):
        pass

    def represent_ordereddict(dumper, data):
        return dumper.represent_mapping('tag:yaml.org,2002:map', data.items())

    _Dumper.add_representer(OrderedDict, represent_ordereddict)
    return yaml.dump(_message_to_ordereddict(msg, truncate_length, no_arr, no_str),
                     Dumper=_Dumper, allow_unicode=True, width=sys.maxsize,
                     default_flow_style=flow_style)


def message_to_yaml(msg: object, truncate_length: int | None = 128, no_arr: bool = False,
                    no_str: bool = False, flow_style: bool = False) -> str:
    """YAML text of a message as ``ros2 topic echo`` prints it (without the ``---``).

    Arrays and strings longer than ``truncate_length`` are cut and end in ``...``
    (None: never); ``no_arr`` / ``no_str`` print only the length of arrays / strings.
    """
    try:
        # deferred: optional: rosidl_runtime_py where installed, else our own rules
        from rosidl_runtime_py.convert import message_to_yaml as ros_message_to_yaml
    except ImportError:
        return _own_message_to_yaml(msg, truncate_length, no_arr, no_str, flow_style)
    return ros_message_to_yaml(msg, truncate_length=truncate_length, no_arr=no_arr,
                               no_str=no_str, flow_style=flow_style)


def _select_field(msg: object, field: str | None) -> object:
    if not field:
        return msg
    value = msg
    for part in field.split('.'):
        if not hasattr(value, part):
            raise TopicCliError(f'message has no field {field!r}')
        value = getattr(value, part)
    return value


# --------------------------------------------------------------------------------------------
# Rate statistics (ros2 topic hz's definitions)
# --------------------------------------------------------------------------------------------

class RateStats:
    """Average rate (Hz) and min / max / std dev of the intervals (s) over ``window`` + 1
    messages, as ``ros2 topic hz`` computes them."""

    __slots__ = ('rate_hz', 'min_s', 'max_s', 'std_s', 'window')

    def __init__(self, rate_hz: float, min_s: float, max_s: float, std_s: float, window: int):
        self.rate_hz, self.min_s, self.max_s, self.std_s, self.window = (
            rate_hz, min_s, max_s, std_s, window)

    def format(self) -> str:
        return (f'average rate: {self.rate_hz:.3f}\n\tmin: {self.min_s:.3f}s max: '
                f'{self.max_s:.3f}s std dev: {self.std_s:.5f}s window: {self.window}')


def rate_stats(intervals_s: Sequence[float]) -> RateStats | None:
    """Statistics of message intervals in seconds; None with no interval (or zero mean)."""
    n = len(intervals_s)
    if n == 0:
        return None
    mean = sum(intervals_s) / n
    if mean <= 0.0:
        return None
    std = math.sqrt(sum((d - mean) ** 2 for d in intervals_s) / n)
    return RateStats(1.0 / mean, min(intervals_s), max(intervals_s), std, n + 1)


# --------------------------------------------------------------------------------------------
# ROS session
# --------------------------------------------------------------------------------------------

class _Session:
    """A hidden node in its own Context, with a single-threaded executor (finite spins)."""

    def __init__(self, ros_args: Sequence[str] = (), use_sim_time: bool = False):
        self.context = Context()
        rclpy.init(args=['pmlsm-topic', *ros_args], context=self.context)
        overrides = [Parameter('use_sim_time', Parameter.Type.BOOL, True)] if use_sim_time else []
        try:
            self.node = Node(f'_pmlsm_topic_{os.getpid()}', context=self.context,
                             enable_rosout=False, start_parameter_services=False,
                             parameter_overrides=overrides)
        except BaseException:
            rclpy.shutdown(context=self.context)     # the context started, the node did not
            raise
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_for(self, seconds: float) -> None:
        """Process callbacks for ``seconds`` seconds."""
        self.spin_until(lambda: False, seconds)

    def spin_until(self, done: Callable[[], bool], timeout_s: float | None,
                   period_s: float = 0.05) -> bool:
        """Spin until ``done()`` (True) or ``timeout_s`` passed (False; None = no limit)."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while not done():
            if not self.context.ok():
                return False
            remaining = period_s if deadline is None else min(period_s, deadline - time.monotonic())
            if remaining <= 0:
                return done()
            self.executor.spin_once(timeout_sec=remaining)
        return True

    def topic_types(self, include_hidden: bool = True) -> dict[str, list[str]]:
        """Topic name -> types as the graph has them now (hidden ``/_x`` topics optional)."""
        topics = dict(self.node.get_topic_names_and_types())
        if not include_hidden:
            topics = {k: v for k, v in topics.items() if not _hidden(k)}
        return topics

    def wait_for_topic(self, topic: str, timeout_s: float, need_publisher: bool = False) -> list[str]:
        """The types of ``topic`` once it is in the graph (with a publisher if asked).

        :raises TopicCliError: not there within ``timeout_s`` seconds.
        """
        found: list[str] = []

        def present() -> bool:
            types = self.topic_types().get(topic)
            if not types:
                return False
            if need_publisher and self.node.count_publishers(topic) == 0:
                return False
            found[:] = types
            return True

        if not self.spin_until(present, timeout_s):
            what = 'has no publisher' if need_publisher and self.topic_types().get(topic) \
                else 'not found'
            nodes = sorted(ns.rstrip('/') + '/' + n for n, ns in
                           self.node.get_node_names_and_namespaces() if n != self.node.get_name())
            raise TopicCliError(f'topic {topic} {what} (waited {timeout_s:g} s; '
                                f'nodes seen: {", ".join(nodes) or "none"})')
        return found

    def close(self) -> None:
        try:
            self.executor.shutdown(timeout_sec=1.0)
            self.node.destroy_node()
        finally:
            self.context.try_shutdown()


def _hidden(topic: str) -> bool:
    return any(part.startswith('_') for part in topic.split('/') if part)


def _topic_name(name: str) -> str:
    return name if name.startswith('/') else '/' + name


# --------------------------------------------------------------------------------------------
# Commands
# --------------------------------------------------------------------------------------------

def _cmd_list(session: _Session, args: argparse.Namespace, out: TextIO) -> int:
    session.spin_for(args.spin_time)
    topics = session.topic_types(include_hidden=args.include_hidden)
    for name in sorted(topics):
        if args.show_types:
            out.write(f'{name} [{", ".join(topics[name])}]\n')
        else:
            out.write(f'{name}\n')
    if args.count_topics:
        out.write(f'{len(topics)}\n')
    return EXIT_OK


def _resolve_type(session: _Session, topic: str, given: str | None, timeout_s: float) -> type:
    types = session.wait_for_topic(topic, timeout_s, need_publisher=True)
    type_name = given or types[0]
    if given is None and len(types) > 1:
        print(f'warning: {topic} has several types {types}; using {type_name}', file=sys.stderr)
    try:
        return message_class(type_name)
    except RecorderError as exc:
        raise TopicCliError(str(exc)) from None


def _cmd_echo(session: _Session, args: argparse.Namespace, out: TextIO) -> int:
    topic = _topic_name(args.topic)
    msg_class = _resolve_type(session, topic, args.message_type, args.timeout)
    wanted = 1 if args.once else args.count
    truncate = args.truncate_length if args.truncate_length > 0 else None
    received = [0]
    errors: list[Exception] = []

    def on_message(msg: object) -> None:
        if wanted is not None and received[0] >= wanted:
            return
        try:
            value = _select_field(msg, args.field)
        except TopicCliError as exc:
            errors.append(exc)
            return
        if hasattr(value, 'get_fields_and_field_types'):
            text = message_to_yaml(value, truncate_length=truncate, no_arr=args.no_arr,
                                   no_str=args.no_str, flow_style=args.flow_style)
        else:
            text = yaml.safe_dump(_convert_value(value, truncate, args.no_arr, args.no_str),
                                  allow_unicode=True, default_flow_style=args.flow_style,
                                  width=sys.maxsize)
            if text.endswith('\n...\n'):
                text = text[:-4]
        out.write(text if text.endswith('\n') else text + '\n')
        out.write('---\n')
        out.flush()
        received[0] += 1

    qos = adapt_qos_to_publishers(session.node.get_publishers_info_by_topic(topic), depth=100)
    session.node.create_subscription(msg_class, topic, on_message, qos)
    if not session.spin_until(lambda: received[0] > 0 or bool(errors), args.timeout):
        print(f'no message on {topic} within {args.timeout:g} s', file=sys.stderr)
        return EXIT_NOT_FOUND
    if errors:
        print(f'pmlsm-topic: {errors[0]}', file=sys.stderr)
        return EXIT_NOT_FOUND
    if wanted is not None:
        # after the first message, later ones may take their time; bounded by --timeout each
        last = [received[0], time.monotonic()]

        def done() -> bool:
            if received[0] != last[0]:
                last[:] = [received[0], time.monotonic()]
            return received[0] >= wanted or time.monotonic() - last[1] > args.timeout

        session.spin_until(done, None)
        if received[0] < wanted:
            print(f'only {received[0]} of {wanted} messages on {topic}', file=sys.stderr)
            return EXIT_NOT_FOUND
        return EXIT_OK
    session.spin_until(lambda: False, None)  # until Ctrl-C
    return EXIT_OK


def _cmd_hz(session: _Session, args: argparse.Namespace, out: TextIO) -> int:
    start = args.started                        # --duration counts from the command's start: ROS's start
    #                                             and discovery included
    topic = _topic_name(args.topic)
    msg_class = _resolve_type(session, topic, args.message_type, args.timeout)
    clock = session.node.get_clock()
    use_node_clock = bool(args.use_sim_time)
    intervals: deque[float] = deque(maxlen=max(1, args.window))
    state = {'last': None, 'count': 0}

    def on_message(_data: bytes, info: dict) -> None:
        # The time DDS received the sample (system clock, ns), not when this callback got to
        # run: a receiver that falls behind at 1 kHz then still measures the arrival rate.
        now = clock.now().nanoseconds if use_node_clock else (info.get('received_timestamp') or time.time_ns())
        if state['last'] is not None and now > state['last']:
            intervals.append((now - state['last']) * 1e-9)
        state['last'] = now
        state['count'] += 1

    qos = adapt_qos_to_publishers(session.node.get_publishers_info_by_topic(topic), depth=1000)
    session.node.create_subscription(msg_class, topic, on_message, qos, raw=True)
    wait = args.timeout if args.duration is None else min(args.timeout,
                                                          max(args.duration - (time.monotonic() - start), 0))
    if not session.spin_until(lambda: state['count'] > 0, wait):
        print(f'no message on {topic} within {wait:g} s', file=sys.stderr)
        return EXIT_NOT_FOUND

    printed = False
    last_count = state['count']
    last_report = time.monotonic()
    try:
        while True:
            period = 1.0
            if args.duration is not None:
                period = min(period, max(0.0, start + args.duration - time.monotonic()))
                if period == 0.0:
                    break
            session.spin_for(period)
            if not session.context.ok():
                break
            now = time.monotonic()
            stats = rate_stats(list(intervals))
            if state['count'] != last_count and stats is not None:
                out.write(stats.format() + '\n')
                out.flush()
                printed = True
                last_count = state['count']
                last_report = now
            elif now - last_report >= 1.0:
                out.write('no new messages\n')
                out.flush()
                last_report = now
            if args.duration is not None and now - start >= args.duration:
                break
    except KeyboardInterrupt:
        pass
    if not printed:
        print(f'fewer than 2 messages on {topic}: no rate', file=sys.stderr)
        return EXIT_NOT_FOUND
    return EXIT_OK


def _cmd_info(session: _Session, args: argparse.Namespace, out: TextIO) -> int:
    topic = _topic_name(args.topic)
    types = session.wait_for_topic(topic, args.timeout)
    # endpoints are discovered one by one: give the graph a moment to settle
    session.spin_for(args.settle_time)
    types = session.topic_types().get(topic, types)
    node = session.node
    publishers = node.get_publishers_info_by_topic(topic)
    subscriptions = node.get_subscriptions_info_by_topic(topic)
    type_text = types[0] if len(types) == 1 else ', '.join(types)
    out.write(f'Type: {type_text}\n')
    if args.verbose:
        out.write('\n')
    out.write(f'Publisher count: {len(publishers)}\n')
    if args.verbose:
        out.write('\n')
        for info in publishers:
            out.write(f'{info}\n\n')
    out.write(f'Subscription count: {len(subscriptions)}\n')
    if args.verbose:
        out.write('\n')
        for info in subscriptions:
            out.write(f'{info}\n\n')
    return EXIT_OK


# --------------------------------------------------------------------------------------------
# Entry point
# --------------------------------------------------------------------------------------------

class _Parser(argparse.ArgumentParser):
    """argparse that raises instead of exiting, so main() can return the code; a usage
    error is one line (what is wrong, and where the help is)."""

    def error(self, message: str):
        self.exit(2, f'{self.prog}: error: {message} (see {self.prog} -h)\n')

    def exit(self, status: int = 0, message: str | None = None):  # noqa: A003
        if message:
            self._print_message(message, sys.stderr)
        raise _ParserExit(status)


class _ParserExit(PmlsmError):
    def __init__(self, status: int):
        super().__init__(status)
        self.status = status


def _build_parser(prog: str) -> argparse.ArgumentParser:
    parser = _Parser(prog=prog, description='Inspect ROS 2 topics (a small ros2 topic).')
    sub = parser.add_subparsers(dest='command', metavar='{list,echo,hz,info}',
                                parser_class=_Parser)
    sub.required = True

    p = sub.add_parser('list', help='list topics')
    p.add_argument('-t', '--show-types', action='store_true', help='also show the types')
    p.add_argument('-c', '--count-topics', action='store_true', help='also print the count')
    p.add_argument('--include-hidden', action='store_true', help='also list hidden topics')
    p.add_argument('--spin-time', '--timeout', dest='spin_time', type=float, default=1.0,
                   help='time to wait for discovery, s (default 1)')

    def add_timeout(p: argparse.ArgumentParser, default: float) -> None:
        p.add_argument('--timeout', type=float, default=default,
                       help=f'wait at most this long for the topic / data, s (default {default:g})')

    p = sub.add_parser('echo', help='print messages as YAML')
    p.add_argument('topic')
    p.add_argument('message_type', nargs='?', default=None,
                   help='pkg/msg/Type (default: the type in the graph)')
    p.add_argument('--once', action='store_true', help='print one message and exit')
    p.add_argument('--count', '--times', dest='count', type=int, default=None,
                   help='print N messages and exit')
    p.add_argument('--field', default=None, help='print only this (dotted) field')
    p.add_argument('--truncate-length', type=int, default=128,
                   help='cut arrays and strings longer than this (0: never; default 128)')
    p.add_argument('--no-arr', action='store_true', help='print array lengths only')
    p.add_argument('--no-str', action='store_true', help='print string lengths only')
    p.add_argument('--flow-style', action='store_true', help='YAML flow style')
    add_timeout(p, 10.0)

    p = sub.add_parser('hz', help='print the receive rate')
    p.add_argument('topic')
    p.add_argument('message_type', nargs='?', default=None)
    p.add_argument('-w', '--window', type=int, default=10000,
                   help='number of intervals averaged (default 10000)')
    p.add_argument('--duration', type=float, default=None,
                   help='measure this long then exit, s (default: until Ctrl-C)')
    p.add_argument('--use-sim-time', action='store_true', help='time arrivals with /clock')
    add_timeout(p, 10.0)

    p = sub.add_parser('info', help='print type and endpoint counts')
    p.add_argument('topic')
    p.add_argument('-v', '--verbose', action='store_true', help='also print every endpoint')
    p.add_argument('--settle-time', type=float, default=0.5,
                   help='extra discovery time once the topic is seen, s (default 0.5)')
    add_timeout(p, 5.0)
    return parser


def main(argv: Sequence[str] | None = None, *, prog: str = 'pmlsm-topic',
         out: TextIO | None = None) -> int:
    """Run one topic command; return 0 (ok), 1 (not found / timeout) or 2 (usage).

    :param argv: the arguments after the program name (default ``sys.argv[1:]``); ROS
        arguments may follow ``--ros-args``.
    :param out: where results are written (default ``sys.stdout``); errors go to stderr.
    """
    started = time.monotonic()                  # hz's --duration counts from here
    argv = list(sys.argv[1:] if argv is None else argv)
    out = sys.stdout if out is None else out
    ros_args: list[str] = []
    if '--ros-args' in argv:
        i = argv.index('--ros-args')
        argv, ros_args = argv[:i], argv[i:]
    try:
        args = _build_parser(prog).parse_args(argv)
    except _ParserExit as exc:
        return EXIT_USAGE if exc.status else EXIT_OK
    args.started = started
    for name in ('count', 'window'):
        if getattr(args, name, None) is not None and getattr(args, name) < 1:
            print(f'{prog}: --{name} must be at least 1', file=sys.stderr)
            return EXIT_USAGE
    for name in ('timeout', 'duration', 'spin_time', 'settle_time'):
        value = getattr(args, name, None)
        if value is not None and (value < 0 or not math.isfinite(value)):
            print(f'{prog}: --{name.replace("_", "-")} must be a finite number >= 0',
                  file=sys.stderr)
            return EXIT_USAGE

    if getattr(args, 'message_type', None) is not None:
        try:                               # a type given is checked before any discovery wait
            message_class(args.message_type)
        except RecorderError as exc:
            print(f'{prog}: {exc}', file=sys.stderr)
            return EXIT_USAGE
    command = {'list': _cmd_list, 'echo': _cmd_echo, 'hz': _cmd_hz, 'info': _cmd_info}
    dds_profiles.on_this_host()            # before the command's participant exists
    session = None
    try:
        try:
            session = _Session(ros_args, use_sim_time=bool(getattr(args, 'use_sim_time', False)))
        except RuntimeError as exc:        # rclpy's UnknownROSArgsError, RCLInvalidROSArgsError, RCLError
            if ros_args[1:]:
                print(f'{prog}: --ros-args {" ".join(ros_args[1:])}: refused by rclpy ({type(exc).__name__}: '
                      f'{" ".join(str(exc).split())}); see \'ros2 run --help\' for the ROS arguments', file=sys.stderr)
                return EXIT_USAGE
            print(f'{prog}: cannot start ROS: {type(exc).__name__}: {" ".join(str(exc).split())}', file=sys.stderr)
            return EXIT_NOT_FOUND
        return command[args.command](session, args, out)
    except TopicCliError as exc:
        print(f'{prog}: {exc}', file=sys.stderr)
        return EXIT_NOT_FOUND
    except (KeyboardInterrupt, ExternalShutdownException):
        return EXIT_OK
    except BrokenPipeError:  # e.g. piped into head
        return EXIT_OK
    finally:
        if session is not None:
            session.close()


if __name__ == '__main__':
    sys.exit(main())

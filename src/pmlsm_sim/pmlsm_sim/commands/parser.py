"""The ``pmlsm`` command line's grammar: every command's arguments, each number checked
against its declaration (:mod:`pmlsm_msgs_py.core.spec`) as it is parsed, a refusal one line
and exit 2. What each command does is :mod:`.cli`'s ``COMMANDS``."""
from __future__ import annotations

import argparse
import typing
from collections.abc import Callable

from pmlsm_coordinator.coupling import STRATEGIES
from pmlsm_msgs_py.core.spec import Spec, check_value, specs
from pmlsm_msgs_py.runtime.domains import MAX_DOMAIN
from pmlsm_sim.bench.scenario import Scenario
from pmlsm_sim.commands import api, sweep


def one_line(text: str) -> str:
    """``text`` with every line break and control character escaped (a file's key or path
    may hold them): an error is one line and cannot forge another, nor colour a terminal."""
    return ''.join(c if c.isprintable() else repr(c)[1:-1] for c in text)


class _Parser(argparse.ArgumentParser):
    """An argument parser whose refusals are one line (``pmlsm run: error: argument --seed:
    ...``, then where the help is) and exit 2."""

    def error(self, message: str) -> typing.NoReturn:
        self.exit(2, f'{self.prog}: error: {one_line(message)} (see {self.prog} -h)\n')


def _spec_type(cls: type, name: str, option: str) -> Callable[[str], object]:
    """An argparse type that parses ``--option`` and checks it against ``cls.name``'s declaration."""
    spec, kind = specs(cls)[name]
    return _checked(spec, kind, option)


def _checked(spec: Spec, kind: type, option: str) -> Callable[[str], object]:
    def parse(text: str) -> object:
        try:
            value = int(text) if kind is int else float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f'{text!r} is not {"an integer" if kind is int else "a number"}; '
                f'allowed: {spec.range_text()}') from None
        try:
            return check_value(spec, kind, option, value, argparse.ArgumentTypeError)
        except argparse.ArgumentTypeError as exc:
            why = f' ({spec.description})' if spec.description else ''
            raise argparse.ArgumentTypeError(str(exc).removeprefix(f'{option} = ') + why) from None
    parse.__name__ = kind.__name__
    return parse


DOMAIN_ID = _checked(Spec('', 0, MAX_DOMAIN, "Fast DDS's ports of a domain above 101 fall into Linux's "
                          'ephemeral port range'), int, '--domain-id')
SEED = _spec_type(Scenario, 'seed', '--seed')
AXES = _spec_type(Scenario, 'axes', '--axes')
DURATION = _spec_type(Scenario, 'duration_s', '--duration')


def _count(low: int, high: int, option: str) -> Callable[[str], object]:
    return _checked(Spec('', low, high), int, option)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog='pmlsm', description='Coordinated PMLSM position control bench.')
    parser.add_argument('--debug', action='store_true', help='show the Python traceback of an unexpected error')
    sub = parser.add_subparsers(dest='command', required=True, parser_class=_Parser)
    for add in (_add_list_command, _add_run_command, _add_compare_command, _add_report_command, _add_sweep_command,
                _add_tune_command, _add_accuracy_command, _add_recover_command, _add_paper_command, _add_launch_command,
                _add_view_command, _add_faults_command, _add_reset_command, _add_lifecycle_command, _add_topic_command):
        add(sub)
    return parser


def _add_list_command(sub: typing.Any) -> None:
    sub.add_parser('list', help='list the shipped scenarios')


def _add_run_command(sub: typing.Any) -> None:
    run = sub.add_parser('run', help='run a scenario in the in-process engine')
    run.add_argument('scenario', help='shipped scenario name (see "pmlsm list") or a YAML file')
    run.add_argument('--out', help='output directory (default runs/SCENARIO)')
    run.add_argument('--seed', type=SEED, help='seed of the random loads')
    run.add_argument('--axes', type=AXES, help='number of axes N >= 2')
    run.add_argument('--duration', type=DURATION, help='simulated duration, s')
    run.add_argument('--no-plots', action='store_true', help='write metrics.json only')
    run.add_argument('--params-file', help='ROS parameter file whose gains (coordinator: coupling, fuzzy, ...; '
                     'every axis alike: smc, pid, ...) are merged over the scenario, e.g. pmlsm tune\'s '
                     'tuned-params.yaml')


def _add_compare_command(sub: typing.Any) -> None:
    cmp_ = sub.add_parser('compare', help='run every strategy on a paper case; print a table like Tables 2-3')
    cmp_.add_argument('case', choices=api.COMPARE_CASES)
    cmp_.add_argument('--strategies', nargs='+', default=list(STRATEGIES), choices=STRATEGIES)
    cmp_.add_argument('--out', help='output directory (default runs/compare)')
    cmp_.add_argument('--seed', type=SEED)
    cmp_.add_argument('--duration', type=DURATION)
    cmp_.add_argument('--engine', choices=api.ENGINES, default='engine',
                      help='in-process engine (default) or the ROS graph (pmlsm launch per strategy)')
    cmp_.add_argument('--domain-id', type=DOMAIN_ID,
                      help='ROS_DOMAIN_ID with --engine ros (default: from the process id)')


def _add_report_command(sub: typing.Any) -> None:
    rep = sub.add_parser('report', help='metrics.json and plots from a recorded bag')
    rep.add_argument('bag', help='bag directory (or .mcap file)')
    rep.add_argument('--out', help='output directory (default: BAG/../report)')
    rep.add_argument('--scenario', help='scenario of the run (default: scenario.yaml beside the bag)')


def _add_sweep_command(sub: typing.Any) -> None:
    swp = sub.add_parser('sweep', help='run a scenario over random draws of the motors (model error)')
    swp.add_argument('scenario')
    swp.add_argument('--draws', type=_count(1, 10_000, '--draws'), default=20)
    swp.add_argument('--seed', type=SEED, default=0, help='seed of the draws')
    swp.add_argument('--duration', type=DURATION, default=5.0)
    swp.add_argument('--mass', type=_spec_type(sweep.Spread, 'mass', '--mass'), default=0.3,
                     help='relative spread of the mover masses (+-)')
    swp.add_argument('--friction', type=_spec_type(sweep.Spread, 'friction', '--friction'), default=0.5,
                     help='relative spread of the viscous frictions')
    swp.add_argument('--kt', type=_spec_type(sweep.Spread, 'force_constant', '--kt'), default=0.1,
                     help='relative spread of the force constants')
    swp.add_argument('--out', help='also write sweep.md and sweep.json here')
    _distributed_arguments(swp)


def _add_tune_command(sub: typing.Any) -> None:
    tun = sub.add_parser('tune', help='search the coupling gains of a strategy (optuna on the Dask engine): '
                         'best gains, Pareto front, a parameter file')
    tun.add_argument('strategy', choices=('acc', 'vgacc'))
    tun.add_argument('--trials', type=_count(1, 10_000, '--trials'), default=40, help='candidates (default 40)')
    tun.add_argument('--seeds', type=_count(1, 100, '--seeds'), default=2,
                     help='seeds 1..N of the random load per candidate (default 2)')
    tun.add_argument('--draws', type=_count(0, 100, '--draws'), default=2,
                     help='model draws per seed beside the catalogue motors (default 2)')
    tun.add_argument('--draw-seed', type=SEED, default=0, help='seed of the model draws')
    tun.add_argument('--duration', type=_checked(Spec('s', 2.0, 3600.0), float, '--duration'), default=5.0,
                     help='simulated seconds per run (default 5: two moves)')
    tun.add_argument('--objective', default='peak_abs_E_um',
                     choices=('peak_abs_E_um', 'ss_max_abs_E_um', 'ss_max_abs_e_um', 'ss_mean_abs_e_um',
                              'overshoot_um', 'settling_ms'),
                     help='figure to minimise, worst over cases and axes (default peak_abs_E_um)')
    tun.add_argument('--slack', type=_checked(Spec('um', 0.0, 1000.0), float, '--slack'), default=0.0,
                     help='how much worse than untuned the ss mean |e| may be, um (default 0)')
    tun.add_argument('--seed', type=SEED, default=0, help='seed of the optimiser')
    tun.add_argument('--batch', type=_count(1, 256, '--batch'), default=4,
                     help='candidates asked for and run together (default 4)')
    tun.add_argument('--out', help='output directory (default runs/tune-STRATEGY)')
    _distributed_arguments(tun)


def _add_accuracy_command(sub: typing.Any) -> None:
    acc = sub.add_parser('accuracy', help='the paper cases over seeds of the random load, checked against '
                         'the accuracy targets (exit 1 if one is not met)')
    acc.add_argument('--seeds', type=_count(1, 1000, '--seeds'), default=5, help='seeds 1..N (default 5)')
    acc.add_argument('--duration', type=_checked(Spec('s', 1.0, 3600.0), float, '--duration'), default=10.0,
                     help='simulated seconds per run (default 10)')
    acc.add_argument('--out', default='runs/accuracy', help='accuracy.md and accuracy.json go here')
    _distributed_arguments(acc)


def _add_recover_command(sub: typing.Any) -> None:
    rec = sub.add_parser('recover', help='rewrite a bag whose recorder was killed into a complete one')
    rec.add_argument('bag', help='bag directory')
    rec.add_argument('--out', help='new bag directory (default: BAG_recovered)')


def _add_paper_command(sub: typing.Any) -> None:
    paper = sub.add_parser('paper', help="the paper's experiment: Tables 2 and 3, Fig. 11")
    paper.add_argument('--out', default='runs/paper')
    paper.add_argument('--seed', type=SEED)
    paper.add_argument('--duration', type=DURATION)


def _add_launch_command(sub: typing.Any) -> None:
    lau = sub.add_parser('launch', help='run a scenario through the ROS 2 graph, one process per node')
    lau.add_argument('scenario')
    lau.add_argument('--out', help='run directory (default runs/SCENARIO-ros)')
    lau.add_argument('--mode', choices=('lockstep', 'realtime'), default='lockstep')
    lau.add_argument('--composed', action='store_true', help='all nodes in one process on one executor')
    lau.add_argument('--no-intra-process', dest='intra_process', action='store_false',
                     help='with --composed: send the control topics through DDS between the nodes of the '
                          'process too (default: handed over in-process while no other process subscribes)')
    lau.add_argument('--trust-outside-writers', action='store_true',
                     help="take the graph's topics from writers outside the run too (default: refused per "
                          'message: the composed process writes every one of its topics itself, and node processes '
                          "take only writers announced under the run's key; the fault suite's message cases use "
                          "this to test the nodes' own checks)")
    lau.add_argument('--record', action='store_true', help='also record every topic to an MCAP bag')
    lau.add_argument('--rt-priority', type=int, default=None, metavar='N',
                     help='real time: SCHED_FIFO priority of the control thread, 1-99 (default 50 composed; '
                          'one process per node asks for it only when given; where not permitted, a warning '
                          'and the normal priority)')
    lau.add_argument('--cpus', metavar='LIST', help='real time: CPUs of the control thread, e.g. 1 or 2-3, or all '
                     '(not pinned) (default composed: the last CPU; the others take the recorder, viewer, '
                     'middleware threads, logs)')
    lau.add_argument('--duration', type=DURATION)
    lau.add_argument('--axes', type=AXES)
    lau.add_argument('--seed', type=SEED)
    lau.add_argument('--domain-id', type=DOMAIN_ID, help='ROS_DOMAIN_ID of the graph (default: from the process id)')
    lau.add_argument('--force', action='store_true',
                     help='start even on a domain where nodes of another graph run (default: refuse, naming them); '
                          'the nodes then bring themselves up without the lifecycle handshake')
    lau.add_argument('--params-file', help='ROS parameter file merged over the generated one (node: '
                     '{ros__parameters: {...}}); a bad field stops the launch with its name')
    lau.add_argument('--monitors', type=_count(0, 100, '--monitors'), default=0, metavar='N',
                     help='drive-state subscribers outside the graph (monitors) to wait for before motion')
    lau.add_argument('--separate', nargs='+', metavar='NODE',
                     help='with --composed: run these nodes as processes of their own (sim, identifier, '
                          'coordinator or axis names)')
    lau.add_argument('--view', action='store_true', help='stream the graph live to Foxglove (ws://127.0.0.1:8765; '
                     'composed: from inside its process, see pmlsm_sim.view)')
    lau.add_argument('--view-host', default=None, metavar='HOST', help='with --view: address to listen on')
    lau.add_argument('--view-port', type=int, default=None, metavar='PORT', help='with --view: WebSocket port')
    lau.add_argument('--view-rate', type=float, default=None, metavar='HZ',
                     help='with --view: messages per topic and second (0: every message; default 100)')
    lau.add_argument('--drives', choices=('sim', 'canopen-sim', 'canopen'), default='sim',
                     help="the drive side: 'sim' (the sim node), 'canopen-sim' (the CANopen drive bridge on "
                          "simulated CiA 402 drives of the scenario's cabinet, python-can's virtual bus) or "
                          "'canopen' (the bridge on real drives: --can-interface, --can-channel, --node-ids)")
    lau.add_argument('--can-interface', metavar='NAME', help="with --drives canopen: python-can's interface "
                     '(socketcan, pcan, kvaser, ...)')
    lau.add_argument('--can-channel', metavar='NAME', help="with --drives canopen: python-can's channel (can0, "
                     'PCAN_USBBUS1, ...)')
    lau.add_argument('--node-ids', type=int, nargs='+', metavar='ID', help="with --drives canopen(-sim): each "
                     "axis's CANopen node id, in the axes order (default 1, 2, ...)")


def _add_view_command(sub: typing.Any) -> None:
    vie = sub.add_parser('view', help='stream a running graph live to Foxglove (a WebSocket server)')
    from pmlsm_sim.view.options import add_arguments  # deferred: rclpy, and only where the launch parser is built
    add_arguments(vie)
    vie.set_defaults(parser=vie)


def _add_faults_command(sub: typing.Any) -> None:
    flt = sub.add_parser('faults', help='run the fault scenarios through the graph; print a table of the figures')
    flt.add_argument('--only', nargs='+', metavar='CASE', help='run only these cases (see --list)')
    flt.add_argument('--list', action='store_true', help='list the cases and exit')
    flt.add_argument('--out', default='runs/faults', help='run directories go here (default runs/faults)')
    flt.add_argument('--domain-id', type=DOMAIN_ID, help='first ROS_DOMAIN_ID (each case takes its own; default: '
                     'from the process id)')
    flt.add_argument('--json', help='also write the figures as JSON here')


def _add_reset_command(sub: typing.Any) -> None:
    rst = sub.add_parser('reset', help="clear a running graph's latched faults and end its hold (every node's "
                         'reset_faults, the coordinator last)')
    rst.add_argument('--wait-s', type=_checked(Spec('s', 0.1, 60.0), float, '--wait-s'), default=3.0, metavar='S',
                     help='how long to look for the graph on ROS_DOMAIN_ID, s (0.1-60, default %(default)s)')
    rst.add_argument('--settle-s', type=_checked(Spec('s', 0.1, 60.0), float, '--settle-s'), default=3.0, metavar='S',
                     help="how long the coordinator's reset is asked again while the others' reports come in, s "
                          '(0.1-60, default %(default)s)')


def _add_lifecycle_command(sub: typing.Any) -> None:
    lif = sub.add_parser('lifecycle', help="get or set a node's lifecycle state, or start a graph's nodes in "
                         'order (like ros2 lifecycle; pmlsm lifecycle -h)', add_help=False)
    lif.add_argument('rest', nargs=argparse.REMAINDER)


def _add_topic_command(sub: typing.Any) -> None:
    top = sub.add_parser('topic', help='list, echo, hz, info (like ros2 topic)', add_help=False)
    top.add_argument('rest', nargs=argparse.REMAINDER)


def _distributed_arguments(parser: argparse.ArgumentParser) -> None:
    """--workers and --scheduler of the commands that run many engine runs (on Dask)."""
    parser.add_argument('--workers', type=_count(1, 256, '--workers'),
                        help='worker processes of the local Dask cluster (default: one per core; 1: serial, '
                             'in this process)')
    parser.add_argument('--scheduler', metavar='ADDRESS',
                        help='run on the Dask cluster whose scheduler is at ADDRESS (tcp://host:8786) instead '
                             'of a local one; its workers need this project installed')

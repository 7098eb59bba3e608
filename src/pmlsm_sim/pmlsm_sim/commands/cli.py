"""The ``pmlsm`` command: run scenarios in the in-process engine and compare strategies.

    pmlsm list
    pmlsm run SCENARIO [--out DIR] [--seed S] [--axes N] [--duration T] [--no-plots] [--params-file P]
    pmlsm compare {paper-noload,paper-spring} [--strategies acc vgacc ...] [--out DIR] [--engine ros]
    pmlsm report BAG [--out DIR] [--scenario FILE]   metrics and plots from a recording
    pmlsm recover BAG [--out DIR]  complete a bag whose recorder was killed
    pmlsm sweep SCENARIO [--draws N] [--mass 0.3] [--friction 0.5] [--kt 0.1]   robustness to model error
    pmlsm tune {acc,vgacc} [--trials N] [--seeds S] [--draws D]   search the coupling gains
    (sweep, accuracy and tune run on Dask: --workers N for a local cluster, --scheduler ADDRESS)
    pmlsm paper [--out DIR]        the paper's experiment: Tables 2 and 3 and Fig. 11
    pmlsm launch SCENARIO [--out DIR] [--mode lockstep|realtime] [--composed] [--record] ...
                   [--params-file P] [--separate NODE ...]
    pmlsm faults [--only CASE ...] [--out DIR]   fault scenarios through the graph: a table of figures
    pmlsm topic list|echo|hz|info ...   topic inspection without the ros2 CLI
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import typing
from collections.abc import Callable
from pathlib import Path

import yaml

from pmlsm_coordinator.coupling import STRATEGIES
from pmlsm_msgs_py.core.spec import Spec, check_value, specs
from pmlsm_msgs_py.recording.bag import BagError, recover
from pmlsm_msgs_py.runtime.domains import MAX_DOMAIN
from pmlsm_msgs_py.runtime.realtime import DEFAULT_PRIORITY, RealtimeRequest, SchedulingError, check_request, parse_cpus
from pmlsm_sim.bench import results
from pmlsm_sim.bench.errors import InputError
from pmlsm_sim.bench.outdir import default_out, prepare_out
from pmlsm_sim.bench.params import read_parameter_file
from pmlsm_sim.bench.results import EXIT_STATUS
from pmlsm_sim.bench.scenario import Scenario, load_scenario
from pmlsm_sim.commands import accuracy, api, sweep, tune
from pmlsm_sim.commands.launch import LIFECYCLE, LaunchError, launch

def _cmd_list(args: argparse.Namespace) -> int:
    for name, description in api.list_scenarios():
        print(f'{name:28s} {description}')
    return 0


def _out(args: argparse.Namespace, suffix: str = '') -> Path:
    """The checked output directory: ``--out``, or runs/<scenario name><suffix>; the
    scenario is validated first (with the command line's overrides), so a refused one leaves
    no directory behind."""
    overrides = {'seed': getattr(args, 'seed', None), 'axes': getattr(args, 'axes', None),
                 'duration_s': getattr(args, 'duration', None)}
    name = load_scenario(args.scenario, overrides).name
    if args.out is not None and not args.out.strip():
        raise InputError('--out: an empty path; name a directory')
    return prepare_out(Path(args.out) if args.out else default_out(name, suffix))


def _cmd_run(args: argparse.Namespace) -> int:
    out = _out(args)
    result = api.run_scenario(args.scenario, out, args.seed, args.axes, args.duration, plots=not args.no_plots,
                              progress=True, params_file=Path(args.params_file) if args.params_file else None)
    print(api.metrics_table({result.scenario.strategy: result.metrics}, result.scenario.name))
    for f in result.extra.get('faults') or []:
        print(f"fault (not safety-rated): {f.get('source', 'axis')} {f['axis']} {f['code']} at sample {f['sample']}"
              + (f": {f['message']}" if f.get('message') else ''))
    print(f'\nwrote {out}/metrics.json; real-time factor {result.metrics["realtime_factor"]:.1f}')
    return 0


def _cmd_compare(args: argparse.Namespace) -> int:
    out = prepare_out(Path(args.out) if args.out else Path('runs') / 'compare')
    table, _ = api.compare(args.case, args.strategies, out, args.seed, args.duration, progress=True,
                           engine=args.engine, domain_id=args.domain_id)
    print(table)
    print(f'\nwrote {out}/{args.case}.md and plots')
    return 0


def _cmd_paper(args: argparse.Namespace) -> int:
    out = prepare_out(Path(args.out))
    titles = {'paper-noload': 'Table 2 (no load)', 'paper-spring': 'Table 3 (spring 10 N/mm)'}
    for case in api.COMPARE_CASES:
        table, _ = api.compare(case, STRATEGIES, out, args.seed, args.duration, progress=True)
        print(f'\n### {titles[case]}\n\n{table}')
    smc = api.run_scenario('paper-noload-parallel', None, args.seed, None, args.duration)
    pid = api.run_scenario('pid-vs-smc', out / 'pid-vs-smc', args.seed, None, args.duration, progress=True)
    print('\n### Fig. 11 (single axes, no coupling): SMC vs PID\n')
    print(api.metrics_table({'SMC': smc.metrics, 'PID': pid.metrics}, 'no load'))
    print(f'\nwrote tables, metrics.json and plots under {out}/')
    return 0


def _cmd_launch(args: argparse.Namespace) -> int:
    if args.params_file:                         # refused before any directory is made
        sc = load_scenario(args.scenario, {'axes': args.axes})
        read_parameter_file(Path(args.params_file), ['sim', 'identifier', 'coordinator', *sc.axis_names])
    try:
        cpus = parse_cpus(args.cpus) if args.cpus is not None else None
        asked = args.rt_priority is not None or cpus is not None
        priority = DEFAULT_PRIORITY if args.rt_priority is None else args.rt_priority
        check_request(priority, cpus, sorted(os.sched_getaffinity(0)))
    except SchedulingError as exc:
        print(f'pmlsm launch: {exc}', file=sys.stderr)
        return 2
    out = _out(args, '-ros')
    box: list = []
    try:
        result = launch(args.scenario, out, args.mode, args.composed, args.duration, args.axes, args.seed,
                        args.domain_id, args.record, Path(args.params_file) if args.params_file else None,
                        args.separate, launcher_box=box, monitors=args.monitors,
                        intra_process=args.intra_process, force=args.force, view=_view_options(args),
                        realtime=RealtimeRequest(priority, cpus) if asked else None,
                        trust_outside_writers=args.trust_outside_writers)
    except LaunchError as exc:
        print(f'pmlsm launch: {exc}', file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        record = box[0].stop_record if box else {}
        codes = record.get('exit_codes', {})
        # The lifecycle process only starts the graph: stopped with it (it may still be closing
        # when motion starts), its status says nothing about the nodes.
        clean = all(c == 0 for name, c in codes.items() if name != LIFECYCLE)
        print(f'pmlsm launch: stopped by the user; every node stopped in {record.get("control_stop_s", 0.0):.2f} s, '
              f'exit codes {codes}', file=sys.stderr)
        return 0 if clean else 1
    print(api.metrics_table({result.metrics['engine']: result.metrics}, result.scenario.name))
    rt = result.metrics.get('realtime')
    if rt:
        p50, p99, peak = (rt['latency_us'][k] for k in ('p50', 'p99', 'max'))

        def fmt(v):
            return 'n/a' if v is None else f'{v:.0f}'
        rtf = rt.get('realtime_factor')
        slow = (f'; real-time factor {rtf:.3f}: below 0.99, the graph did not keep up with the wall clock'
                if rtf is not None and rtf < 0.99 else (f'; real-time factor {rtf:.3f}' if rtf is not None else ''))
        print(f"\nrealtime: {rt['ticks']} samples, {rt['deadline_misses']} deadline misses "
              f"({100 * rt['deadline_miss_ratio']:.2f} %; {rt.get('overrun_periods', 0)} periods the sim's timer "
              f"overran), latency p50/p99/max {fmt(p50)}/{fmt(p99)}/{fmt(peak)} us{slow}")
        sched = rt.get('scheduling')
        if sched:
            print(f"scheduling: control thread {sched['policy']}"
                  f"{' ' + str(sched['priority']) if sched['policy'] == 'SCHED_FIFO' else ''} on CPU "
                  f"{','.join(map(str, sched['cpus']))}, the rest on {','.join(map(str, sched['other_cpus']))}, "
                  f"memory {'locked' if sched['memory_locked'] else 'not locked'}")
        steal = {cpu: ms for cpu, ms in ((rt.get('control_loop') or {}).get('cpu_steal_ms') or {}).items() if ms > 0}
        if steal:                     # a virtual machine's CPU taken by its host: no guest priority helps
            control = {str(c) for c in (sched or {}).get('cpus', [])}
            mark = {cpu: ' (the control thread\'s)' if cpu in control else '' for cpu in steal}
            taken = ', '.join(f'{ms:.0f} ms of CPU {cpu}{mark[cpu]}' for cpu, ms in steal.items())
            print(f'steal: the hypervisor took {taken} from this virtual machine during the run (/proc/stat); '
                  'the control thread cannot keep a deadline while its CPU is taken')
    reasons = result.metrics.get('status_reasons') or []
    if reasons:                               # results.run_status: one line per fault, hold, loss, writer
        print('\nfaults (not safety-rated):')
        for reason in reasons:
            print(f'  {reason}')
    rejected = {k: v for k, v in (result.metrics.get('rejected') or {}).items() if v}
    if rejected:
        print(f'\nrefused messages: {rejected}')
    recording = result.metrics.get('recording')
    if recording:
        where = 'in-process' if recording['in_process'] else 'by a recorder process'
        if recording['complete']:
            total = sum(v['recorded'] for v in recording['topics'].values())
            print(f'\nrecorded {where}: {total} messages in {out / "bag"}, every topic as published')
        else:
            print(f'\nrecorded {where}: the bag differs from what was published: '
                  + (recording.get('reason') or '; '.join(f"{t} {v['recorded']} of {v['published']}"
                                                          for t, v in recording['topics'].items()
                                                          if v['recorded'] != v['published'])))
    print(f'\nwrote {out}/metrics.json; real-time factor {result.metrics["realtime_factor"]:.2f}')
    status = result.metrics.get('status', 'ok')
    if status != 'ok':
        reasons = result.metrics.get('status_reasons') or []
        print(f'pmlsm launch: the run is {status}: ' + '; '.join(reasons[:3])
              + (f' (and {len(reasons) - 3} more in metrics.json)' if len(reasons) > 3 else ''), file=sys.stderr)
    return EXIT_STATUS.get(status, 1)


def _cmd_view(args: argparse.Namespace) -> int:
    # deferred: rclpy and foxglove, for pmlsm view only (pmlsm run needs no ROS)
    from pmlsm_sim.view.options import check_arguments
    from pmlsm_sim.view.outside import run  # deferred: rclpy and foxglove, for pmlsm view only (pmlsm run needs no ROS)
    check_arguments(args.parser, args)
    return run(args)


def _view_options(args: argparse.Namespace) -> dict | None:
    """The launcher's view options from ``--view*`` (None without ``--view``)."""
    # deferred: rclpy, for --view only (pmlsm run needs no ROS)
    from pmlsm_sim.view.tap import DEFAULT_HOST, DEFAULT_PORT, DEFAULT_RATE_HZ
    given = [name for name in ('view_host', 'view_port', 'view_rate') if getattr(args, name) is not None]
    if not args.view:
        if given:
            print(f'pmlsm launch: --{given[0].replace("_", "-")} needs --view', file=sys.stderr)
            raise SystemExit(2)
        return None
    port = DEFAULT_PORT if args.view_port is None else args.view_port
    rate = DEFAULT_RATE_HZ if args.view_rate is None else args.view_rate
    from pmlsm_sim.view.options import view_problem  # deferred: rclpy, for --view only (pmlsm run needs no ROS)
    problem = view_problem(port, rate, prefix='--view-')
    if problem:
        print(f'pmlsm launch: {problem}', file=sys.stderr)
        raise SystemExit(2)
    return {'host': args.view_host or DEFAULT_HOST, 'port': port, 'rate_hz': rate}


def _cmd_reset(args: argparse.Namespace) -> int:
    # deferred: rclpy, for pmlsm reset only (pmlsm run needs no ROS)
    from pmlsm_sim.commands.reset import main as reset_main
    return reset_main(args.wait_s, args.settle_s)


def _cmd_faults(args: argparse.Namespace) -> int:
    from pmlsm_sim.faults import CASES, run_cases, table  # deferred: rclpy and the message types, for pmlsm faults only
    if args.list:
        for name, case in CASES.items():
            print(f'{name:24s} {case.description}')
        return 0
    unknown = [c for c in args.only or [] if c not in CASES]
    if unknown:
        raise InputError(f'--only {" ".join(unknown)}: no such case; cases: {", ".join(CASES)}')
    rows = run_cases(args.only or list(CASES), prepare_out(Path(args.out)), args.domain_id, progress=True)
    print(table(rows))
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2) + '\n')
    return 0 if all(r['passed'] for r in rows) else 1


def _cmd_report(args: argparse.Namespace) -> int:
    # deferred: the bag reader (mcap, 0.1 s), for pmlsm report only
    from pmlsm_sim.bench.report import ReportError, report
    bag = Path(args.bag)
    out = Path(args.out) if args.out else bag.parent / 'report'
    if args.scenario:
        load_scenario(args.scenario)                           # a refused scenario: exit 2
    try:
        result = report(bag, args.scenario)
    except ReportError as exc:
        print(f'pmlsm report: {exc}', file=sys.stderr)
        return 1
    results.write_run(result, prepare_out(out))
    print(api.metrics_table({'bag': result.metrics}, result.scenario.name))
    # deferred: the bag reader (mcap, 0.1 s), for pmlsm report only
    from pmlsm_sim.bench.report import gap_text, left_out_text
    gaps = result.extra.get('gaps') or {}
    print('\nsamples missing per topic: ' + ('; '.join(f'{t}: {gap_text(g)}' for t, g in gaps.items() if g)
                                             or f'none on {", ".join(gaps)}'))
    left_out = result.extra.get('left_out') or {}
    if left_out:
        print(f'messages left out (not scored): {left_out_text(left_out)}')
    print(f'\nwrote {out}/metrics.json and plots')
    return 0


def _distributed_arguments(parser: argparse.ArgumentParser) -> None:
    """--workers and --scheduler of the commands that run many engine runs (on Dask)."""
    parser.add_argument('--workers', type=_count(1, 256, '--workers'),
                        help='worker processes of the local Dask cluster (default: one per core; 1: serial, '
                             'in this process)')
    parser.add_argument('--scheduler', metavar='ADDRESS',
                        help='run on the Dask cluster whose scheduler is at ADDRESS (tcp://host:8786) instead '
                             'of a local one; its workers need this project installed')


def _cmd_sweep(args: argparse.Namespace) -> int:
    load_scenario(args.scenario)
    out = prepare_out(Path(args.out)) if args.out else None
    rows = sweep.sweep(args.scenario, args.draws, sweep.Spread(args.mass, args.friction, args.kt), args.seed,
                       args.duration, workers=args.workers, scheduler=args.scheduler)
    table = sweep.sweep_table(args.scenario, rows)
    print(table)
    if out is not None:
        (out / 'sweep.md').write_text(table + '\n')
        (out / 'sweep.json').write_text(json.dumps(rows, indent=2) + '\n')
    return 0 if all(r['stable'] for r in rows) else 1


def _cmd_tune(args: argparse.Namespace) -> int:
    settings = tune.TuneSettings(args.strategy, args.trials, args.seeds, args.draws, args.draw_seed, args.duration,
                            args.objective, args.slack, args.seed, args.batch)
    out = prepare_out(Path(args.out) if args.out else Path('runs') / f'tune-{args.strategy}')
    result = tune.tune(settings, args.workers, args.scheduler)
    text = tune.table(result)
    print(text)
    (out / 'tune.md').write_text(text + '\n')
    (out / 'tune.json').write_text(json.dumps(_finite(result), indent=2, allow_nan=False) + '\n')
    tune.plot(result, out / 'pareto.png')
    written = ['tune.md', 'tune.json', 'pareto.png']
    params = tune.parameter_file(result)
    if params:
        (out / 'tuned-params.yaml').write_text(yaml.safe_dump(params, sort_keys=False))
        written.append('tuned-params.yaml (pmlsm run/launch --params-file)')
    print(f'\nwrote {out}/: {", ".join(written)}')
    return 0 if result['best'] is not None else 1


def _cmd_accuracy(args: argparse.Namespace) -> int:
    out = prepare_out(Path(args.out))
    result = accuracy.accuracy(list(range(1, args.seeds + 1)), args.duration, args.workers, args.scheduler)
    text = accuracy.table(result)
    print(text)
    (out / 'accuracy.md').write_text(text + '\n')
    (out / 'accuracy.json').write_text(json.dumps(_finite({**result, 'targets': accuracy.check(result)}), indent=2,
                                                  allow_nan=False) + '\n')
    print(f'\nwrote {out}/accuracy.md and accuracy.json')
    return 0 if all(row['met'] for row in accuracy.check(result)) else 1


def _finite(value: object) -> object:
    """``value`` with every non-finite float as None (JSON has no Infinity or NaN)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    return value


def _cmd_recover(args: argparse.Namespace) -> int:
    if args.out is not None:
        target = Path(args.out)
        if not args.out.strip() or (target.exists() and not target.is_dir()) or \
                any(p.exists() and not p.is_dir() for p in target.parents):
            raise InputError(f'--out {args.out}: not a directory that can be created')
    damaged: list[dict] = []
    try:
        counts = recover(args.bag, args.out, damaged)
    except BagError as exc:
        print(f'pmlsm recover: {exc}', file=sys.stderr)
        return 1
    except OSError as exc:
        print(f'pmlsm recover: cannot write the recovered bag: {exc.strerror or exc} ({exc.filename})',
              file=sys.stderr)
        return 1
    for topic, count in sorted(counts.items()):
        print(f'{topic}: {count} messages recovered')
    for d in damaged:
        print(f"left out a damaged record (opcode 0x{d['opcode']:02x}, bytes {d['offset']}-{d['offset'] + d['length']} "
              f"of {d['file']}): {d['why']}")
    return 0


def _cmd_lifecycle(args: argparse.Namespace) -> int:
    from pmlsm_msgs_py.runtime.lifecycle import main as lifecycle_main  # deferred: rclpy, for pmlsm lifecycle only
    return lifecycle_main(args.rest)


def _cmd_topic(args: argparse.Namespace) -> int:
    from pmlsm_msgs_py.cli.topic import main as topic_main  # deferred: rclpy, for pmlsm topic only
    return topic_main(args.rest, prog='pmlsm topic')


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
    sub.add_parser('list', help='list the shipped scenarios').set_defaults(func=_cmd_list)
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
    run.set_defaults(func=_cmd_run)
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
    cmp_.set_defaults(func=_cmd_compare)
    rep = sub.add_parser('report', help='metrics.json and plots from a recorded bag')
    rep.add_argument('bag', help='bag directory (or .mcap file)')
    rep.add_argument('--out', help='output directory (default: BAG/../report)')
    rep.add_argument('--scenario', help='scenario of the run (default: scenario.yaml beside the bag)')
    rep.set_defaults(func=_cmd_report)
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
    swp.set_defaults(func=_cmd_sweep)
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
    tun.set_defaults(func=_cmd_tune)
    acc = sub.add_parser('accuracy', help='the paper cases over seeds of the random load, checked against '
                         'the accuracy targets (exit 1 if one is not met)')
    acc.add_argument('--seeds', type=_count(1, 1000, '--seeds'), default=5, help='seeds 1..N (default 5)')
    acc.add_argument('--duration', type=_checked(Spec('s', 1.0, 3600.0), float, '--duration'), default=10.0,
                     help='simulated seconds per run (default 10)')
    acc.add_argument('--out', default='runs/accuracy', help='accuracy.md and accuracy.json go here')
    _distributed_arguments(acc)
    acc.set_defaults(func=_cmd_accuracy)
    rec = sub.add_parser('recover', help='rewrite a bag whose recorder was killed into a complete one')
    rec.add_argument('bag', help='bag directory')
    rec.add_argument('--out', help='new bag directory (default: BAG_recovered)')
    rec.set_defaults(func=_cmd_recover)
    paper = sub.add_parser('paper', help="the paper's experiment: Tables 2 and 3, Fig. 11")
    paper.add_argument('--out', default='runs/paper')
    paper.add_argument('--seed', type=SEED)
    paper.add_argument('--duration', type=DURATION)
    paper.set_defaults(func=_cmd_paper)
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
    lau.set_defaults(func=_cmd_launch)
    vie = sub.add_parser('view', help='stream a running graph live to Foxglove (a WebSocket server)')
    from pmlsm_sim.view.options import add_arguments  # deferred: rclpy, and only where the launch parser is built
    add_arguments(vie)
    vie.set_defaults(func=_cmd_view, parser=vie)
    flt = sub.add_parser('faults', help='run the fault scenarios through the graph; print a table of the figures')
    flt.add_argument('--only', nargs='+', metavar='CASE', help='run only these cases (see --list)')
    flt.add_argument('--list', action='store_true', help='list the cases and exit')
    flt.add_argument('--out', default='runs/faults', help='run directories go here (default runs/faults)')
    flt.add_argument('--domain-id', type=DOMAIN_ID, help='first ROS_DOMAIN_ID (each case takes its own; default: '
                     'from the process id)')
    flt.add_argument('--json', help='also write the figures as JSON here')
    flt.set_defaults(func=_cmd_faults)
    rst = sub.add_parser('reset', help="clear a running graph's latched faults and end its hold (every node's "
                         'reset_faults, the coordinator last)')
    rst.add_argument('--wait-s', type=_checked(Spec('s', 0.1, 60.0), float, '--wait-s'), default=3.0, metavar='S',
                     help='how long to look for the graph on ROS_DOMAIN_ID, s (0.1-60, default %(default)s)')
    rst.add_argument('--settle-s', type=_checked(Spec('s', 0.1, 60.0), float, '--settle-s'), default=3.0, metavar='S',
                     help="how long the coordinator's reset is asked again while the others' reports come in, s "
                          '(0.1-60, default %(default)s)')
    rst.set_defaults(func=_cmd_reset)
    lif = sub.add_parser('lifecycle', help="get or set a node's lifecycle state, or start a graph's nodes in "
                         'order (like ros2 lifecycle; pmlsm lifecycle -h)', add_help=False)
    lif.add_argument('rest', nargs=argparse.REMAINDER)
    lif.set_defaults(func=_cmd_lifecycle)
    top = sub.add_parser('topic', help='list, echo, hz, info (like ros2 topic)', add_help=False)
    top.add_argument('rest', nargs=argparse.REMAINDER)
    top.set_defaults(func=_cmd_topic)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run one ``pmlsm`` command: exit 0 done, 1 failed (a run, a check), 2 refused input
    (one line naming the file, field or argument), 130 interrupted."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ['topic']:                    # its own options, -h included
        from pmlsm_msgs_py.cli.topic import main as topic_main  # deferred: rclpy, for pmlsm topic only
        command, debug = 'topic', '--debug' in argv
        run = lambda: topic_main([a for a in argv[1:] if a != '--debug'], prog='pmlsm topic')  # noqa: E731
    elif argv[:1] == ['lifecycle']:
        from pmlsm_msgs_py.runtime.lifecycle import main as lifecycle_main  # deferred: rclpy, for pmlsm lifecycle only
        command, debug = 'lifecycle', '--debug' in argv
        run = lambda: lifecycle_main([a for a in argv[1:] if a != '--debug'])  # noqa: E731
    else:
        args = build_parser().parse_args(argv)
        command, debug = args.command, args.debug
        run = lambda: args.func(args)  # noqa: E731
    try:
        return run()
    except InputError as exc:
        print(f'pmlsm {command}: error: {one_line(str(exc))}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except Exception as exc:                      # noqa: BLE001 - the last word of a command line tool
        if debug or os.environ.get('PMLSM_DEBUG'):
            raise
        print(f'pmlsm {command}: internal error: {type(exc).__name__}: {one_line(str(exc))} '
              '(run with --debug for the traceback)', file=sys.stderr)
        return 1


if __name__ == '__main__':
    sys.exit(main())

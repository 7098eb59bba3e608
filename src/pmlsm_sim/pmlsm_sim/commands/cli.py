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
from pmlsm_msgs_py.runtime.scheduling import (DEFAULT_PRIORITY, RealtimeRequest, SchedulingError, check_request,
                                              parse_cpus)
from pmlsm_sim.bench import results
from pmlsm_sim.bench.errors import InputError
from pmlsm_sim.bench.outdir import default_out, prepare_out
from pmlsm_sim.bench.params import read_parameter_file
from pmlsm_sim.bench.results import EXIT_STATUS
from pmlsm_sim.bench.scenario import load_scenario
from pmlsm_sim.commands import accuracy, api, sweep, tune
from pmlsm_sim.commands.launch import LIFECYCLE, LaunchError, launch
from pmlsm_sim.commands.parser import build_parser, one_line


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
                        trust_outside_writers=args.trust_outside_writers, drives=_drive_options(args))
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
        _print_realtime(rt)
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
        _print_recording(recording, out)
    print(f'\nwrote {out}/metrics.json; real-time factor {result.metrics["realtime_factor"]:.2f}')
    status = result.metrics.get('status', 'ok')
    if status != 'ok':
        reasons = result.metrics.get('status_reasons') or []
        print(f'pmlsm launch: the run is {status}: ' + '; '.join(reasons[:3])
              + (f' (and {len(reasons) - 3} more in metrics.json)' if len(reasons) > 3 else ''), file=sys.stderr)
    return EXIT_STATUS.get(status, 1)


def _print_realtime(rt: dict[str, typing.Any]) -> None:
    """The real-time figures of a launched run, in a few lines (metrics.json has them all)."""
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


def _print_recording(recording: dict[str, typing.Any], out: Path) -> None:
    """Whether the bag holds what the nodes published."""
    where = 'in-process' if recording['in_process'] else 'by a recorder process'
    if recording['complete']:
        total = sum(v['recorded'] for v in recording['topics'].values())
        print(f'\nrecorded {where}: {total} messages in {out / "bag"}, every topic as published')
    else:
        print(f'\nrecorded {where}: the bag differs from what was published: '
              + (recording.get('reason') or '; '.join(f"{t} {v['recorded']} of {v['published']}"
                                                      for t, v in recording['topics'].items()
                                                      if v['recorded'] != v['published'])))


def _cmd_view(args: argparse.Namespace) -> int:
    # deferred: rclpy and foxglove, for pmlsm view only (pmlsm run needs no ROS)
    from pmlsm_sim.view.options import check_arguments
    from pmlsm_sim.view.outside import run  # deferred: rclpy and foxglove, for pmlsm view only (pmlsm run needs no ROS)
    check_arguments(args.parser, args)
    return run(args)


def _drive_options(args: argparse.Namespace) -> dict | None:
    """The bridge's parameters from ``--drives`` and ``--can-*``/``--node-ids`` (None: the sim node)."""
    bus = {'can_interface': args.can_interface, 'can_channel': args.can_channel}
    if args.drives != 'canopen' and any(bus.values()):
        print('pmlsm launch: --can-interface and --can-channel are for --drives canopen (the simulated drives '
              "are on python-can's virtual bus)", file=sys.stderr)
        raise SystemExit(2)
    if args.drives == 'sim':
        if args.node_ids:
            print('pmlsm launch: --node-ids needs --drives canopen or canopen-sim', file=sys.stderr)
            raise SystemExit(2)
        return None
    if args.drives == 'canopen' and not all(bus.values()):
        print('pmlsm launch: --drives canopen needs --can-interface and --can-channel', file=sys.stderr)
        raise SystemExit(2)
    if args.drives == 'canopen' and args.mode != 'realtime':
        print('pmlsm launch: --drives canopen needs --mode realtime (real drives hold their torque between '
              'SYNCs, which only real time sends every sample time)', file=sys.stderr)
        raise SystemExit(2)
    return {'drives': args.drives, **{k: v for k, v in bus.items() if v},
            **({'node_ids': list(args.node_ids)} if args.node_ids else {})}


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
    from pmlsm_msgs_py.recording.bag import BagError, recover  # deferred: the bag and mcap, for pmlsm recover only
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


#: What each command runs (the grammar is :func:`.parser.build_parser`'s).
COMMANDS: dict[str, Callable[[argparse.Namespace], int]] = {
    'list': _cmd_list,
    'run': _cmd_run,
    'compare': _cmd_compare,
    'report': _cmd_report,
    'sweep': _cmd_sweep,
    'tune': _cmd_tune,
    'accuracy': _cmd_accuracy,
    'recover': _cmd_recover,
    'paper': _cmd_paper,
    'launch': _cmd_launch,
    'view': _cmd_view,
    'faults': _cmd_faults,
    'reset': _cmd_reset,
    'lifecycle': _cmd_lifecycle,
    'topic': _cmd_topic,
}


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
        run = lambda: COMMANDS[args.command](args)  # noqa: E731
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

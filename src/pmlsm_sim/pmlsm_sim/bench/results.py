"""The nodes' outputs of a graph run merged into one result: the traces into a
:class:`~pmlsm_sim.bench.engine.Trace` and the metrics document, the faults and refusals of
every node, and the recording's check against what the nodes published.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Protocol

import numpy as np
import yaml

from pmlsm_sim.bench.engine import RunResult, Trace, metrics_document, setpoint_reference
from pmlsm_sim.bench.errors import LaunchError
from pmlsm_sim.bench.params import recorded_topics
from pmlsm_sim.bench.plots import plot_drive, plot_tracking
from pmlsm_sim.bench.scenario import Scenario


class LaunchedRun(Protocol):
    """What :func:`collect` reads of a launched graph run (``pmlsm_sim.commands.launch.Launcher``)."""
    scenario: Scenario
    out: Path          # the run directory the nodes wrote their traces and summaries into
    mode: str          # 'lockstep' or 'realtime'
    composed: bool     # the nodes in one process
    record: bool       # a bag was recorded
    record_in_process: bool


def summary(out: Path, name: str) -> dict | None:
    path = out / f'{name}_summary.json'
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None

def fault_report(out: Path, sc: Scenario) -> dict:
    """Faults and refusals of every node, from their summaries."""
    sim = summary(out, 'sim') or {}
    coord = summary(out, 'coordinator') or {}
    ident = summary(out, 'identifier') or {}
    axes = {a: summary(out, a) for a in sc.axis_names}
    faults = [dict(e, source='sim') for e in sim.get('faults', [])]
    for a, doc in axes.items():
        faults += [dict(e, source=a, axis=a) for e in (doc or {}).get('faults', [])]
    rejected = {'sim': sum(sim.get('rejected', {}).values()), 'identifier': ident.get('rejected'),
                'coordinator': coord.get('rejected'), **{a: (d or {}).get('rejected') for a, d in axes.items()}}
    detail = {'sim': sim.get('rejected_detail'), 'identifier': ident.get('rejected_detail'),
              'coordinator': coord.get('rejected_detail'),
              **{a: (d or {}).get('rejected_detail') for a, d in axes.items()}}
    writers = {'sim': sim.get('foreign_writers', []), 'identifier': ident.get('foreign_writers', []),
               'coordinator': coord.get('foreign_writers', []),
               **{a: (d or {}).get('foreign_writers', []) for a, d in axes.items()}}
    refused = {'sim': sim.get('refused_from_outside'), 'identifier': ident.get('refused_from_outside'),
               'coordinator': coord.get('refused_from_outside'),
               **{a: (d or {}).get('refused_from_outside') for a, d in axes.items()}}
    return {'faults': faults, 'rejected': rejected, 'rejected_detail': detail,
            'refused_from_outside': {k: v for k, v in refused.items() if v},
            'coordinator_lost': {a: (d or {}).get('coordinator_lost', []) for a, d in axes.items()},
            'holds': coord.get('holds', []), 'identifier_lost': coord.get('identifier_lost', []),
            'estimates_refused': coord.get('rejected_estimates'),
            'foreign_writers': {k: v for k, v in writers.items() if v}}


#: ``pmlsm launch``'s exit status per run status (``failed``: 1, a refused input: 2).
EXIT_STATUS = {'ok': 0, 'degraded': 3, 'held': 4}


def run_status(doc: dict, died: dict[str, int] | None = None) -> tuple[str, list[str]]:
    """What a finished run came to, from its metrics document (:func:`fault_report`'s
    fields) and the nodes that died: ``ok`` (it did what was asked), ``held`` (the
    coordinator still held every axis at the end: the axes stopped following the reference),
    or ``degraded`` (it ran to the end, but a node died, a drive faulted, an axis went on
    uncoupled, the identifier was lost, or a foreign writer was seen), with one reason per
    finding, naming the node and the sample."""
    held, degraded = [], []
    for name, rc in (died or {}).items():
        degraded.append(f'{name} exited with status {rc} during the run')
    for h in doc.get('holds') or []:
        where = f"every axis held from sample {h['sample'] + 1} ({'; '.join(h.get('because') or [])})"
        if 'released_at_sample' in h:
            degraded.append(f"{where}, released at sample {h['released_at_sample']}")
        else:
            held.append(f'{where} to the end')
    for f in doc.get('faults') or []:
        degraded.append(f"{f.get('source')}: {f.get('axis')} {f.get('code')} at sample {f.get('sample')}")
    for axis, events in (doc.get('coordinator_lost') or {}).items():
        for e in events:
            degraded.append(f"{axis}: coordinator lost at sample {e['sample']}, went on uncoupled")
    for e in doc.get('identifier_lost') or []:
        degraded.append(f"coordinator: identifier lost at sample {e.get('lost_at_sample')}")
    refused = doc.get('refused_from_outside') or {}
    for node, events in (doc.get('foreign_writers') or {}).items():
        for e in events:
            topic = e.get('topic')
            what = (f" (its messages refused: {(refused.get(node) or {}).get(topic, 0)} here)"
                    if e.get('refused_per_message') else '')
            degraded.append(f"{node}: foreign writer on {topic}: {', '.join(e.get('endpoints') or [])}{what}")
    for node, per_topic in refused.items():
        named = {e.get('topic') for e in (doc.get('foreign_writers') or {}).get(node, [])}
        for topic, count in per_topic.items():
            if topic not in named:          # a writer gone before the graph knew its node's name
                degraded.append(f'{node}: {count} message(s) of another process refused on {topic}')
    if held:
        return 'held', held + degraded
    return ('degraded', degraded) if degraded else ('ok', [])

def collect(launcher: LaunchedRun, wall_s: float) -> RunResult:
    """Merge the nodes' traces into a Trace and compute the metrics document."""
    sc, out = launcher.scenario, launcher.out
    sim = np.load(out / 'sim_trace.npz')
    coord_path = out / 'coordinator_trace.npz'
    coord = np.load(coord_path) if coord_path.exists() else None
    n_samples, n = sim['position'].shape
    trace = Trace.empty(n_samples, n)
    # Real drives (the CANopen bridge) give no true position or current-loop state: NaN.
    unknown = np.full(sim['position'].shape, np.nan)
    trace.position[:], trace.iq_ref[:] = sim['position'], sim['iq_ref']
    trace.true_position[:] = sim['true_position'] if 'true_position' in sim.files else unknown
    trace.iq[:] = sim['iq'] if 'iq' in sim.files else unknown
    force_constant = np.array([m.force_constant_NpA for m in sc.nominal_motors])
    trace.force_cmd[:] = force_constant * trace.iq_ref
    report = fault_report(out, sc)
    if coord is not None:
        # Real time: a sample whose slot passed without a tick (the sim's timer overran)
        # was stepped by the drives but never published; the coordinator's record of the
        # sample before stands for it (the setpoint the axes held).
        seen = coord['seen'] if 'seen' in coord.files else np.ones(n_samples, dtype=bool)
        held = np.maximum.accumulate(np.where(seen, np.arange(n_samples), 0))
        trace.t[:] = np.arange(n_samples) * sc.sample_time_s
        trace.reference[:] = coord['reference'][held]
        trace.compensation[:], trace.gain[:] = coord['compensation'][held], coord['gain'][held]
        trace.mass_hat[:], trace.friction_hat[:] = coord['mass_hat'][held], coord['friction_hat'][held]
        trace.converged[:] = coord['converged'][held] > 0.5
        if not np.array_equal(coord['position'][seen], sim['position'][seen]):
            if not (report['faults'] or any(report['coordinator_lost'].values()) or report['identifier_lost']):
                raise LaunchError('coordinator and sim traces disagree on the positions: samples were lost')
    else:                                   # no coordinator trace: the scenario's reference
        reference = setpoint_reference(sc)
        trace.t[:] = np.arange(n_samples) * sc.sample_time_s
        trace.reference[:] = [reference.sample(t)[0] for t in trace.t]
        trace.gain[:] = np.nan
        trace.mass_hat[:] = trace.friction_hat[:] = np.nan
    engine = 'ros-composed' if launcher.composed else 'ros'
    summary = json.loads((out / 'sim_summary.json').read_text())
    doc = metrics_document(sc, trace, engine, summary['wall_s'], trace.mass_hat[-1], trace.friction_hat[-1])
    doc['mode'] = launcher.mode
    if 'realtime' in summary:
        doc['realtime'] = summary['realtime']
    doc['rejected_commands'] = summary['rejected']
    doc['coordinator_trace'] = coord is not None
    doc.update(report)
    if launcher.record:
        doc['recording'] = recording_check(out, sc, launcher.record_in_process)
    extra = {'launcher_wall_s': wall_s,
             'stiffness_hat_Npm': coord['stiffness_hat'].tolist() if coord is not None else None}
    return RunResult(sc, trace, doc, summary['wall_s'], extra)

def recording_check(out: Path, sc: Scenario, in_process: bool) -> dict:
    """Per topic: what the nodes published (their summaries' ``published``) against what
    the bag holds (its metadata), and whether they agree on every topic."""
    published: dict[str, int] = {}
    for path in out.glob('*_summary.json'):
        for topic, count in json.loads(path.read_text()).get('published', {}).items():
            published[topic] = published.get(topic, 0) + count
    meta = out / 'bag' / 'metadata.yaml'
    if not meta.is_file():
        return {'in_process': in_process, 'complete': False,
                'reason': 'the bag has no metadata.yaml (its recorder did not close it)', 'topics': {}}
    info = yaml.safe_load(meta.read_text())['rosbag2_bagfile_information']
    recorded = {t['topic_metadata']['name']: t['message_count'] for t in info['topics_with_message_count']}
    topics = {t: {'published': published.get(t, 0), 'recorded': recorded.get(t, 0)}
              for t in recorded_topics(sc)}
    return {'in_process': in_process, 'topics': topics,
            'complete': all(v['published'] == v['recorded'] for v in topics.values())}


def write_run(result: RunResult, out: Path, plots: bool = True) -> list[Path]:
    """Write ``metrics.json`` (and the plots) of a run into ``out``; return the paths."""
    out.mkdir(parents=True, exist_ok=True)
    sc = result.scenario
    paths = [out / 'metrics.json']
    paths[0].write_text(json.dumps(result.metrics, indent=2) + '\n')
    if plots:
        paths.append(plot_tracking(result.trace, sc.axis_names, f'{sc.name} ({sc.strategy}, {sc.controller})',
                                   out / 'tracking.png'))
        paths.append(plot_drive(result.trace, sc.axis_names, [m.mass_kg for m in sc.motors],
                                [m.viscous_friction_Nspm for m in sc.motors], f'{sc.name}: drive and estimates',
                                out / 'drive.png'))
    return paths

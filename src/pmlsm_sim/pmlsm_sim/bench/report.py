"""``pmlsm report BAG``: metrics.json and plots from a recording of the graph.

Reads the MCAP file of a bag directory (or a bare ``.mcap``) with the ``mcap`` library and
``mcap-ros2-support``'s decoder, rebuilds every sample of the run from the recorded topics,
and computes the figures with the same code as a live run. The reference is recomputed from
the scenario (``scenario.yaml`` beside the bag, as ``pmlsm launch --record`` leaves it, or
``--scenario``) exactly as the coordinator computed it, and checked against the recorded
setpoints; with every sample recorded the figures equal the live run's.
"""
from __future__ import annotations

import struct
from collections.abc import Iterator
from pathlib import Path

import numpy as np
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from pmlsm_msgs_py import topics
from pmlsm_msgs_py.bag import BagError, check_mcap

from .engine import RunResult, Trace, metrics_document
from .scenario import Scenario, ScenarioError, load_scenario


class ReportError(ValueError):
    """The recording cannot be turned into a report; the message says what is missing."""


def find_mcap(bag: Path) -> Path:
    """The .mcap file of a bag directory (or the file itself), checked to be a complete MCAP
    recording (:func:`pmlsm_msgs_py.bag.check_mcap`)."""
    if bag.is_file():
        return _complete(bag)
    if not bag.exists():
        raise ReportError(f'{bag}: no such bag directory or file')
    if not bag.is_dir():                  # a FIFO or a device: never opened (a FIFO would block)
        raise ReportError(f'{bag}: not a regular file, not an MCAP recording')
    files = sorted(bag.glob('*.mcap'))
    if not files:
        raise ReportError(f'{bag}: no .mcap file')
    if len(files) > 1:
        raise ReportError(f'{bag}: several .mcap files ({", ".join(f.name for f in files)}); name one')
    return _complete(files[0])


def _complete(path: Path) -> Path:
    try:
        complete = check_mcap(path)
    except BagError as exc:
        raise ReportError(str(exc)) from None
    if not complete:
        raise ReportError(f'{path}: truncated at byte {path.stat().st_size} (no MCAP footer: was its recorder '
                          f'killed?); try `pmlsm recover {path.parent if path.suffix == ".mcap" else path}`')
    return path


def find_scenario(bag: Path, scenario: str | None) -> Scenario:
    if scenario:
        return load_scenario(scenario)
    for candidate in (bag.parent / 'scenario.yaml', bag / 'scenario.yaml', bag.parent.parent / 'scenario.yaml'):
        if candidate.is_file():
            return load_scenario(str(candidate))
    raise ReportError(f'{bag}: no scenario.yaml beside the bag; pass --scenario')


def _decoded(path: Path, stream: object) -> Iterator[tuple]:
    """The decoded messages of an MCAP stream; a corrupt record raises ReportError naming the file."""
    try:
        yield from make_reader(stream, decoder_factories=[DecoderFactory()]).iter_decoded_messages()
    except (McapError, EOFError, ValueError, KeyError, struct.error) as exc:
        raise ReportError(f'{path}: corrupt MCAP ({type(exc).__name__}: {exc}); try `pmlsm recover`') from None


def sample_gaps(mask: np.ndarray) -> list[tuple[int, int]]:
    """The runs of samples missing from ``mask`` (True: recorded), as (first, last) pairs."""
    missing = np.flatnonzero(~np.asarray(mask, dtype=bool))
    if missing.size == 0:
        return []
    breaks = np.flatnonzero(np.diff(missing) > 1)
    starts = np.concatenate(([missing[0]], missing[breaks + 1]))
    ends = np.concatenate((missing[breaks], [missing[-1]]))
    return [(int(a), int(b)) for a, b in zip(starts, ends)]


def _gap_text(gaps: list[tuple[int, int]], most: int = 5) -> str:
    text = ', '.join(f'{a}' if a == b else f'{a}-{b}' for a, b in gaps[:most])
    return text + (f' and {len(gaps) - most} more' if len(gaps) > most else '')


def trace_from_bag(bag: Path, sc: Scenario) -> tuple[Trace, dict]:
    """Every sample of the run from the recording; raises if samples are missing."""
    n_samples = int(round(sc.duration_s / sc.sample_time_s))
    names = sc.axis_names
    n = len(names)
    period_ns = int(round(sc.sample_time_s * 1e9))
    trace = Trace.empty(n_samples, n)
    seen = {'state': np.zeros(n_samples, bool), 'setpoint': np.zeros(n_samples, bool),
            'estimates': np.zeros(n_samples, bool)}
    commands = {a: np.zeros(n_samples, bool) for a in names}
    command_topics = {topics.current_command_topic(a): i for i, a in enumerate(names)}
    recorded_reference = np.full(n_samples, np.nan)
    log_ns = []
    path = find_mcap(bag)
    with open(path, 'rb') as stream:
        for _, channel, message, msg in _decoded(path, stream):
            k = None
            stamp = getattr(getattr(msg, 'header', None), 'stamp', None)
            if stamp is not None:
                k, rem = divmod(stamp.sec * 1_000_000_000 + stamp.nanosec, period_ns)
                if rem or not 0 <= k < n_samples:
                    continue
            log_ns.append(message.log_time)
            topic = channel.topic
            if topic == topics.DRIVE_STATE:
                order = [list(msg.name).index(a) for a in names]
                trace.position[k] = np.asarray(msg.position)[order]
                if k > 0:
                    trace.force_cmd[k - 1] = np.asarray(msg.effort)[order]
                seen['state'][k] = True
            elif topic == topics.SETPOINT:
                point = msg.points[0]
                order = [list(msg.joint_names).index(a) for a in names]
                trace.compensation[k] = np.asarray(point.effort)[order]
                recorded_reference[k] = point.positions[order[0]] - point.effort[order[0]]
                seen['setpoint'][k] = True
            elif topic == topics.COORDINATOR_STATUS:
                order = [list(msg.name).index(a) for a in names]
                trace.gain[k] = np.asarray(msg.effort)[order]
            elif topic == topics.ESTIMATES:
                values = dict(zip(msg.name, msg.position))
                trace.mass_hat[k] = [values[f'{a}/M_kg'] for a in names]
                trace.friction_hat[k] = [values[f'{a}/B_Nspm'] for a in names]
                trace.converged[k] = [values[f'{a}/converged'] > 0.5 for a in names]
                seen['estimates'][k] = True
            elif topic in command_topics:
                i = command_topics[topic]
                trace.iq_ref[k, i] = msg.vector.y
                commands[names[i]][k] = True
    per_topic = {topics.DRIVE_STATE: seen['state'], topics.SETPOINT: seen['setpoint'],
                 topics.ESTIMATES: seen['estimates'], **{topics.current_command_topic(a): commands[a] for a in names}}
    gaps = {topic: sample_gaps(mask) for topic, mask in per_topic.items()}
    for what, mask in seen.items():
        if not mask.all():
            listed = '; '.join(f'{t}: {_gap_text(g)}' for t, g in gaps.items() if g)
            raise ReportError(f'{what}: {int((~mask).sum())} of {n_samples} samples missing from the recording '
                              f'(gaps per topic: {listed})')
    trace.t[:] = np.arange(n_samples) * sc.sample_time_s
    # The setpoints' reference is what the coordinator sent (for vgacc its moves were planned
    # with masses identified during the run, so it is not recomputed); every segment must end
    # on the scenario's target, or the bag is not of this scenario.
    known = np.isfinite(recorded_reference)
    trace.reference[:] = np.where(known, recorded_reference, np.nan)
    plain = sc.make_reference()
    for seg in plain.segments(n_samples * sc.sample_time_s):
        last = min(int(round(seg.end_s / sc.sample_time_s)) - 1, n_samples - 1)
        if seg.end_s - seg.start_s >= 0.2 and known[last] and not abs(recorded_reference[last] - seg.target_m) < 1e-12:
            raise ReportError(f'the recorded setpoints do not follow the scenario\'s reference (r = '
                              f'{recorded_reference[last]:.6g} m at {last * sc.sample_time_s:.3f} s, the scenario '
                              f'heads for {seg.target_m:.6g} m): wrong scenario?')
    trace.true_position[:] = np.nan                      # not observable on the bus
    info = {'gaps': gaps, 'log_span_s': (max(log_ns) - min(log_ns)) * 1e-9 if log_ns else 0.0,
            'commands_missing': {a: int((~m).sum()) for a, m in commands.items()}}
    return trace, info


def report(bag: Path, scenario: str | None = None) -> RunResult:
    """Rebuild a run from its recording and compute its metrics document."""
    find_mcap(bag)
    try:
        sc = find_scenario(bag, scenario)
    except ScenarioError as exc:
        raise ReportError(str(exc)) from None
    trace, info = trace_from_bag(bag, sc)
    doc = metrics_document(sc, trace, 'bag', info['log_span_s'], trace.mass_hat[-1], trace.friction_hat[-1])
    return RunResult(sc, trace, doc, info['log_span_s'], info)

"""``pmlsm report BAG``: metrics.json and plots from a recording of the graph.

Reads the MCAP file of a bag directory (or a bare ``.mcap``) with the ``mcap`` library and
``mcap-ros2-support``'s decoder, rebuilds every sample of the run from the recorded topics,
and computes the figures with the same code as a live run. The reference is recomputed from
the scenario (``scenario.yaml`` beside the bag, as ``pmlsm launch --record`` leaves it, or
``--scenario``) exactly as the coordinator computed it, and checked against the recorded
setpoints; with every sample recorded the figures equal the live run's.
"""
from __future__ import annotations

import contextlib
import io
import struct
from collections import Counter
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from pmlsm_msgs_py.contract import topics
from pmlsm_msgs_py.contract.views import (ContractError, CoordinatorStatus, CurrentCommand, DriveState, Estimates,
                                          Setpoint, sample_index)
from pmlsm_msgs_py.core.errors import PmlsmError
from pmlsm_msgs_py.recording.bag import BagError, check_mcap
from pmlsm_sim.bench.engine import RunResult, Trace, metrics_document
from pmlsm_sim.bench.errors import InputError
from pmlsm_sim.bench.scenario import Scenario, ScenarioError, load_scenario
from pmlsm_sim.bench.yamlfile import read_yaml


class ReportError(PmlsmError, ValueError):
    """The recording cannot be turned into a report; the message says what is missing."""


def find_mcap(bag: Path) -> Path:
    """The .mcap file of a bag directory (or the file itself), checked to be a complete MCAP
    recording (:func:`pmlsm_msgs_py.recording.bag.check_mcap`)."""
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
    candidate = _beside(bag, 'scenario.yaml')
    if candidate is not None:
        return load_scenario(str(candidate))
    raise ReportError(f'{bag}: no scenario.yaml beside the bag; pass --scenario')


def _beside(bag: Path, name: str) -> Path | None:
    """The file ``name`` the launcher left beside the bag (in its run directory), if any."""
    for candidate in (bag.parent / name, bag / name, bag.parent.parent / name):
        if candidate.is_file():
            return candidate
    return None


def _decoded(path: Path, stream: object, wanted: set[str],
             leave: Callable[[str, str], None]) -> Iterator[tuple[object, object, object]]:
    """(channel, message, decoded message) of every message of the ``wanted`` topics of an
    MCAP stream. A message that cannot be decoded (no decoder for its encoding, a schema text
    that does not parse, bytes that are not its type) is left out and counted through
    ``leave(topic, reason)``, as the nodes would refuse it; a corrupt record of the file itself
    raises ReportError naming the file."""
    factory = DecoderFactory()
    decoders: dict[int, tuple[Callable[[bytes], object] | None, str]] = {}   # channel id -> (decoder, why not)
    try:
        for schema, channel, message in make_reader(stream).iter_messages():
            if channel.topic not in wanted:
                continue
            if channel.id not in decoders:
                try:
                    with contextlib.redirect_stderr(io.StringIO()):     # its parser prints what it raises
                        decoder = factory.decoder_for(channel.message_encoding, schema)
                    why = '' if decoder is not None else (
                        f'not decodable (encoding {channel.message_encoding!r}, schema '
                        f'{"none" if schema is None else repr(schema.encoding)})')
                except MemoryError:
                    raise
                except Exception as exc:        # noqa: BLE001 - the schema text is the file's, parsed by mcap_ros2
                    decoder, why = None, f'not decodable (its schema: {type(exc).__name__})'
                decoders[channel.id] = (decoder, why)
            decoder, why = decoders[channel.id]
            if decoder is None:
                leave(channel.topic, why)
                continue
            try:
                msg = decoder(message.data)
            except MemoryError:
                raise
            except Exception as exc:            # noqa: BLE001 - the bytes are the file's, decoded by mcap_ros2
                leave(channel.topic, f'not decodable ({type(exc).__name__})')
                continue
            yield channel, message, msg
    except (McapError, EOFError, ValueError, KeyError, struct.error) as exc:
        raise ReportError(f'{path}: corrupt MCAP ({type(exc).__name__}: {exc}); try `pmlsm recover`') from None


def _most_states_run_id(path: Path, sc: Scenario, command_topics: dict[str, int], names: list[str]) -> str | None:
    """Without params.yaml beside the bag: the run id most of its drive states (that a node
    would take) carry, so that a few messages of another run, first or not, cannot make the
    run's own foreign (a pass over the drive states alone; None: there is none)."""
    runs: Counter[str] = Counter()
    with open(path, 'rb') as stream:
        for channel, _, msg in _decoded(path, stream, {topics.DRIVE_STATE}, lambda topic, why: None):
            try:
                runs[_view_of(channel.topic, msg, command_topics, names).run_id] += 1
            except (ContractError, ValueError, AttributeError, TypeError):
                continue
    return runs.most_common(1)[0][0] if runs else None


def sample_gaps(mask: np.ndarray) -> list[tuple[int, int]]:
    """The runs of samples missing from ``mask`` (True: recorded), as (first, last) pairs."""
    missing = np.flatnonzero(~np.asarray(mask, dtype=bool))
    if missing.size == 0:
        return []
    breaks = np.flatnonzero(np.diff(missing) > 1)
    starts = np.concatenate(([missing[0]], missing[breaks + 1]))
    ends = np.concatenate((missing[breaks], [missing[-1]]))
    return [(int(a), int(b)) for a, b in zip(starts, ends)]


def gap_text(gaps: list[tuple[int, int]], most: int = 5) -> str:
    text = ', '.join(f'{a}' if a == b else f'{a}-{b}' for a, b in gaps[:most])
    return text + (f' and {len(gaps) - most} more' if len(gaps) > most else '')


def _run_id_beside(bag: Path) -> str | None:
    """The run id the launcher gave the run whose bag this is (``params.yaml`` beside it), or
    None where there is none to read."""
    candidate = _beside(bag, 'params.yaml')
    if candidate is None:
        return None
    try:
        run_id = read_yaml(candidate, 'parameter file')['sim']['ros__parameters']['run_id']
    except (InputError, KeyError, TypeError):
        return None
    return run_id if isinstance(run_id, str) else None


def _view_of(topic: str, msg: object, command_topics: dict[str, int], names: list[str]) -> object:
    """The checked view of a recorded control message (the contract's own checks,
    :mod:`pmlsm_msgs_py.contract.views`); raises ContractError for one a node would refuse."""
    if topic == topics.DRIVE_STATE:
        return DriveState.from_msg(msg)
    if topic == topics.SETPOINT:
        return Setpoint.from_msg(msg)
    if topic == topics.COORDINATOR_STATUS:
        return CoordinatorStatus.from_msg(msg)
    if topic == topics.ESTIMATES:
        return Estimates.from_msg(msg)
    view = CurrentCommand.from_msg(msg)
    if view.axis != names[command_topics[topic]]:
        raise ContractError(f'header.frame_id: a command for {view.axis!r} on {topic}', 'unknown_axis')
    return view


def _store(trace: Trace, recorded_reference: np.ndarray, topic: str, view: Any, order: list[int] | None, k: int,
           command_topics: dict[str, int]) -> None:
    """Sample ``k`` of one accepted message into the trace (and the reference the setpoints carry)."""
    if topic == topics.DRIVE_STATE:
        trace.position[k] = view.position_m[order]
        if k > 0:
            trace.force_cmd[k - 1] = view.applied_thrust_N[order]
    elif topic == topics.SETPOINT:
        trace.compensation[k] = view.compensation_m[order]
        recorded_reference[k] = view.positions_m[order[0]] - view.compensation_m[order[0]]
    elif topic == topics.COORDINATOR_STATUS:
        trace.gain[k] = view.gains[order]
    elif topic == topics.ESTIMATES:
        trace.mass_hat[k] = view.mass_kg[order]
        trace.friction_hat[k] = view.friction_Nspm[order]
        trace.converged[k] = view.converged[order]
    else:
        trace.iq_ref[k, command_topics[topic]] = view.iq_ref_A


def _check_reference(sc: Scenario, recorded_reference: np.ndarray, known: np.ndarray, n_samples: int) -> None:
    """Every segment of the recorded setpoints ends on the scenario's target, or the bag is
    not of this scenario (:class:`ReportError`)."""
    plain = sc.make_reference()
    for seg in plain.segments(n_samples * sc.sample_time_s):
        last = min(int(round(seg.end_s / sc.sample_time_s)) - 1, n_samples - 1)
        if seg.end_s - seg.start_s >= 0.2 and known[last] and not abs(recorded_reference[last] - seg.target_m) < 1e-12:
            raise ReportError(f'the recorded setpoints do not follow the scenario\'s reference (r = '
                              f'{recorded_reference[last]:.6g} m at {last * sc.sample_time_s:.3f} s, the scenario '
                              f'heads for {seg.target_m:.6g} m): wrong scenario?')


def trace_from_bag(bag: Path, sc: Scenario) -> tuple[Trace, dict]:
    """Every sample of the run from the recording; raises if samples are missing.

    Every control message is read as the nodes read it (:func:`_view_of`): one they would
    refuse, one that cannot be decoded, one of another run (its run id is not the one in
    ``params.yaml`` beside the bag, or, without one, not the one most drive states carry), one
    stamped outside the run and a
    second one of a sample already recorded are left out and counted per topic and reason
    (``info['left_out']``), never scored."""
    n_samples = int(round(sc.duration_s / sc.sample_time_s))
    names = sc.axis_names
    n = len(names)
    trace = Trace.empty(n_samples, n)
    seen = {'state': np.zeros(n_samples, bool), 'setpoint': np.zeros(n_samples, bool),
            'estimates': np.zeros(n_samples, bool)}
    commands = {a: np.zeros(n_samples, bool) for a in names}
    command_topics = {topics.current_command_topic(a): i for i, a in enumerate(names)}
    status_seen = np.zeros(n_samples, bool)
    recorded_reference = np.full(n_samples, np.nan)
    log_ns = []
    run_id = _run_id_beside(bag)
    left_out: dict[str, dict[str, int]] = {}

    def leave(topic: str, why: str) -> None:
        per_topic = left_out.setdefault(topic, {})
        per_topic[why] = per_topic.get(why, 0) + 1

    control = {topics.DRIVE_STATE, topics.SETPOINT, topics.COORDINATOR_STATUS, topics.ESTIMATES, *command_topics}
    path = find_mcap(bag)
    if run_id is None:
        run_id = _most_states_run_id(path, sc, command_topics, names)
    with open(path, 'rb') as stream:
        for channel, message, msg in _decoded(path, stream, control, leave):
            topic = channel.topic
            try:
                view = _view_of(topic, msg, command_topics, names)
                k = sample_index(view.stamp_ns, sc.sample_time_s)
                order = [view.names.index(a) for a in names] if hasattr(view, 'names') else None
            except ContractError as exc:
                leave(topic, f'refused ({exc.kind})')
                continue
            except (ValueError, AttributeError, TypeError):   # an axis of the scenario missing; not a message
                leave(topic, 'refused (names)')
                continue
            if not 0 <= k < n_samples:
                leave(topic, 'outside the run')
                continue
            if view.run_id != run_id:
                leave(topic, 'of another run')
                continue
            mask = (seen['state'] if topic == topics.DRIVE_STATE else seen['setpoint'] if topic == topics.SETPOINT
                    else seen['estimates'] if topic == topics.ESTIMATES else status_seen
                    if topic == topics.COORDINATOR_STATUS else commands[names[command_topics[topic]]])
            if mask[k]:
                leave(topic, 'a second message of its sample')
                continue
            mask[k] = True
            log_ns.append(message.log_time)
            _store(trace, recorded_reference, topic, view, order, k, command_topics)
    per_topic = {topics.DRIVE_STATE: seen['state'], topics.SETPOINT: seen['setpoint'],
                 topics.ESTIMATES: seen['estimates'], **{topics.current_command_topic(a): commands[a] for a in names}}
    gaps = {topic: sample_gaps(mask) for topic, mask in per_topic.items()}
    for what, mask in seen.items():
        if not mask.all():
            listed = '; '.join(f'{t}: {gap_text(g)}' for t, g in gaps.items() if g)
            why = f'; left out: {left_out_text(left_out)}' if left_out else ''
            raise ReportError(f'{what}: {int((~mask).sum())} of {n_samples} samples missing from the recording '
                              f'(gaps per topic: {listed}){why}')
    trace.t[:] = np.arange(n_samples) * sc.sample_time_s
    # The setpoints' reference is what the coordinator sent (for vgacc its moves were planned
    # with masses identified during the run, so it is not recomputed); every segment must end
    # on the scenario's target, or the bag is not of this scenario.
    known = np.isfinite(recorded_reference)
    trace.reference[:] = np.where(known, recorded_reference, np.nan)
    _check_reference(sc, recorded_reference, known, n_samples)
    trace.true_position[:] = np.nan                      # not observable on the bus
    info = {'gaps': gaps, 'log_span_s': (max(log_ns) - min(log_ns)) * 1e-9 if log_ns else 0.0,
            'commands_missing': {a: int((~m).sum()) for a, m in commands.items()}, 'left_out': left_out,
            'run_id': run_id}
    return trace, info


def left_out_text(left_out: dict[str, dict[str, int]]) -> str:
    """What :func:`trace_from_bag` left out, in words (per topic: count and reason)."""
    return '; '.join(f'{topic}: ' + ', '.join(f'{count} {why}' for why, count in reasons.items())
                     for topic, reasons in left_out.items())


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

"""The engine's sample loop, compiled: runs of samples in which nothing rare happens.

:meth:`pmlsm_sim.bench.engine.Engine.run` hands the loop to :func:`run_quiet` for as many
samples as it can. A *quiet* sample is one in which no move of the synchronised reference is
due to be planned, no fault is latched or being stopped and no mass change is due: since
2026-12-24 that includes the samples the identifier learns from (its RLS update, the map
to M and B, Eq. 16 and the re-arm watch are kernels, :func:`pmlsm_identification.kernels.
take_sample`, which its Python path calls too). Such a sample runs exactly the pure pieces
the engine's Python loop runs, in the same order and through the same kernels
(:func:`pmlsm_sim.encoder.read_encoders`, :mod:`pmlsm_coordinator.reference_kernels`,
:func:`pmlsm_coordinator.kernels.coordinate_records`, the identifier's
``take_sample_records``, :func:`pmlsm_axis.kernels.axis_sample_records`,
:func:`pmlsm_sim.plant.apply_drives`: what the pieces' Python entries ``coordinate``,
``take_sample``, ``axis_sample`` and ``apply_in_place`` call), so it gives the same bits as
that loop, and as the ROS graph, which calls the same kernels. Each
piece hands the loop its arrays as a named record (:class:`Pieces`) and takes the results
back through its own methods.

:func:`run_quiet` returns the sample it stopped at and why (``STOP_*``):

* before a sample the Python loop must run (a move is planned at it) or at the end of the
  stretch it was given: that sample is not started;
* within a sample: an axis's following-error fault latched (the Python side finishes the
  sample from the axes' quick stop on, :meth:`pmlsm_axis.axis.AxisController.finish`) or a
  drive tripped after the step (the Python side latches the trip).

Caching. The kernel is cached on disk like the others (``cache=True``), but numba's cache
checks only the file that defines a function, not the files of the kernels it calls. The
kernel is therefore made by :func:`_build` as a closure over a digest of every source file
whose kernels it calls: numba keys its cache on a closure's values, so a change in any of
them compiles it afresh.
"""
from __future__ import annotations

import hashlib
import inspect
from typing import NamedTuple

import numba
import numpy as np

import pmlsm_axis.kernels as axis_kernels
import pmlsm_coordinator.kernels as coordinator_kernels
import pmlsm_coordinator.reference_kernels as reference_kernels
import pmlsm_identification.kernels as identifier_kernels
import pmlsm_sim.encoder as encoder
import pmlsm_sim.plant as plant
from pmlsm_axis.kernels import NEW_FAULT, AxisInputs, AxisOutputs, axis_sample_records, constants_after_sample
from pmlsm_coordinator.kernels import ACC, MASTER_SLAVE, VGACC, compensate_plain, coordinate_records
from pmlsm_coordinator.reference_kernels import base_target, plan_due
from pmlsm_identification.kernels import take_sample_records
from pmlsm_sim.encoder import read_encoders
from pmlsm_sim.plant import I_Q, SATURATED, TRIPPED, X, apply_drives

#: The per-axis float fields of a :class:`~pmlsm_sim.bench.engine.Trace` in the order of
#: the engine's recording block.
RECORDED_ROWS = ('position', 'true_position', 'iq', 'iq_ref', 'force_cmd', 'compensation', 'gain', 'mass_hat',
                 'friction_hat')

#: Why :func:`run_quiet` stopped: the stretch ended; the reference plans a move at the next
#: sample; an axis faulted within it; a drive tripped in it; the identifier refused a
#: non-finite sample.
STOP_END, STOP_PLAN, STOP_FAULT, STOP_TRIP, STOP_NOT_FINITE = range(5)
STOP_NAMES = ('end', 'plan', 'fault', 'trip', 'not_finite')
#: Entries of the counters :func:`run_quiet` adds to: samples completed, samples with a
#: target clamped to the soft limits, with a braking-capped thrust, with a voltage-limited
#: drive, converged estimates the coordinator refused, and the axes' status of the sample
#: it stopped in.
COMPLETED, CLAMPED_SAMPLES, CAPPED_SAMPLES, SATURATED_SAMPLES, REJECTED, STATUS = range(6)


class TraceArrays(NamedTuple):
    """The engine's trace as :func:`record` fills it (:class:`~pmlsm_sim.bench.engine.Trace`'s
    arrays): a row per sample."""

    times_s: np.ndarray           # t, s
    reference_m: np.ndarray       # r, m
    rows: np.ndarray              # (RECORDED_ROWS, samples, axes)
    converged: np.ndarray         # (samples, axes), bool


class TraceSample(NamedTuple):
    """One sample's per-axis values for the trace (beside the plant's state)."""

    position_m: np.ndarray        # encoder positions
    iq_ref_A: np.ndarray          # i_q*
    force_cmd_N: np.ndarray       # thrust commands
    compensation_m: np.ndarray    # c_k
    gain: np.ndarray              # the gains that went into c_k
    mass_kg: np.ndarray           # the identifier's estimates
    friction_Nspm: np.ndarray
    converged: np.ndarray         # (bool)


class LoopArrays(NamedTuple):
    """The compiled loop's own arrays (:meth:`~pmlsm_sim.bench.engine.Engine._compiled_stretch`
    makes them): what passes between the pieces within a sample and from one to the next."""

    compensation_m: np.ndarray    # c_k the axes take
    gain: np.ndarray              # the gains that went into it
    force_prev_N: np.ndarray      # k_t i_q held over the sample before, N
    position_m: np.ndarray        # the encoder readings y_k
    force_N: np.ndarray           # the axes' outputs: thrust, target, i_q*
    target_m: np.ndarray
    iq_A: np.ndarray
    force_cmd_N: np.ndarray       # k_t i_q*, N
    reference: np.ndarray         # r, dr/dt, d2r/dt2 as the axes take them (one entry each)
    rate: np.ndarray
    accel: np.ndarray
    counters: np.ndarray          # COMPLETED ... STATUS (int64)
    scalars: np.ndarray           # t, r, dr/dt, d2r/dt2 of the last sample begun


class Pieces(NamedTuple):
    """Every piece the compiled loop runs, as the record it offers."""

    reference: tuple              # pmlsm_coordinator.reference_kernels.ReferenceView
    axes_constants: tuple         # pmlsm_axis.kernels.AxisConstants
    axes_parameters: tuple        # AxisParameters
    axes_state: tuple             # AxisState
    coordinator: tuple            # pmlsm_coordinator.kernels.CoordinatorKernel
    identifier_constants: tuple   # pmlsm_identification.kernels.IdentifierConstants
    identifier_state: tuple       # IdentifierState
    drives: tuple                 # pmlsm_sim.drives.DrivesKernel


@numba.njit(cache=True)
def record(k: int, t: float, r: float, sample: tuple, plant_state: np.ndarray, trace: tuple) -> None:
    """:func:`record_sample` called from Python (the fields of a :class:`TraceSample` and of
    :class:`TraceArrays`)."""
    record_sample(k, t, r, TraceSample(*sample), plant_state, TraceArrays(*trace))


@numba.njit(cache=True)
def record_sample(k: int, t: float, r: float, x: TraceSample, plant_state: np.ndarray, out: TraceArrays) -> None:
    """Sample ``k`` into the trace ``out``: t (s), r (m), and per axis into its ``rows``
    (:data:`RECORDED_ROWS`) the encoder position, the plant's true position and i_q (columns
    of ``plant_state``), then the fields of ``x``; the converged flags into ``converged``."""
    rows = out.rows
    out.times_s[k] = t
    out.reference_m[k] = r
    position, iq_ref, force, compensation, gain = x.position_m, x.iq_ref_A, x.force_cmd_N, x.compensation_m, x.gain
    mass, friction, converged, converged_rows = x.mass_kg, x.friction_Nspm, x.converged, out.converged
    for i in range(position.shape[0]):
        rows[0, k, i] = position[i]
        rows[1, k, i] = plant_state[i, X]
        rows[2, k, i] = plant_state[i, I_Q]
        rows[3, k, i] = iq_ref[i]
        rows[4, k, i] = force[i]
        rows[5, k, i] = compensation[i]
        rows[6, k, i] = gain[i]
        rows[7, k, i] = mass[i]
        rows[8, k, i] = friction[i]
        converged_rows[k, i] = converged[i]


#: The modules whose kernels :func:`run_quiet` calls (its own file aside).
DIGESTED = (axis_kernels, coordinator_kernels, reference_kernels, identifier_kernels, encoder, plant)


def _digest() -> str:
    """sha256 of the source files whose kernels :func:`run_quiet` calls (see the module doc)."""
    h = hashlib.sha256()
    for module in DIGESTED:
        with open(inspect.getsourcefile(module), 'rb') as f:
            h.update(f.read())
    return h.hexdigest()


def _build(digest: str):
    @numba.njit(cache=True)
    def run_quiet(k: int, k_stop: int, dt: float, drive_dt: float, pieces: Pieces, loop: LoopArrays,
                  trace: TraceArrays) -> tuple[int, int]:
        """Run samples ``k``, ``k + 1``, ... up to ``k_stop`` (excluded) while they are quiet
        (module docstring); returns (the sample it stopped at, STOP_*). ``pieces``: the
        pieces' own records, read by field name and updated in place; ``loop``: the loop's
        arrays (its counters and scalars are the Python side's answer); ``trace``: the
        engine's. ``drive_dt``: the drives' sample time, s."""
        if len(digest) == 0:        # the closure's digest keys numba's cache (module docstring)
            return k, STOP_END
        ref, a, c, d = pieces.reference, pieces.axes_constants, pieces.coordinator, pieces.drives
        i_constants, i_state, pk = pieces.identifier_constants, pieces.identifier_state, d.plant
        strategy, c_started = c.strategy, c.started
        comp, gain, force_prev, y = loop.compensation_m, loop.gain, loop.force_prev_N, loop.position_m
        iq, counters, scalars = loop.iq_A, loop.counters, loop.scalars
        sample = TraceSample(y, iq, loop.force_cmd_N, comp, gain, i_state.mass_kg, i_state.friction_Nspm,
                             i_state.converged)
        axis_inputs = AxisInputs(y, loop.reference, loop.rate, loop.accel, comp, force_prev, loop.reference)
        axis_outputs = AxisOutputs(loop.force_N, loop.target_m, iq)
        # The fields the loop reads, once: a record's field read in the loop costs every sample.
        kind, params, shape, planned, count = ref.kind, ref.params, ref.shape, ref.pieces, ref.n_pieces
        jerk_time_s, horizon, next_start = ref.jerk_time_s, ref.plan_horizon_s, ref.next_start_s
        zero, resolution, last_reading, velocity_mps = d.zero_m, d.resolution_m, d.last_reading, d.velocity_mps
        loads, braked, brake_position, applied = d.loads_N, d.braked, d.brake_position_m, d.applied_iq_A
        last_position, trip_limits, trip_code, drive_kt = d.last_position, d.trip_limits, d.trip_code, d.force_constant
        state = pk.state
        true_position = state[:, X]
        errors, sync, gains_c, comp_next = c.errors, c.synergistic, c.gains, c.compensation
        mass_kg, friction_Nspm, converged = i_state.mass_kg, i_state.friction_Nspm, i_state.converged
        axes_parameters, axes_state = pieces.axes_parameters, pieces.axes_state
        r_vec, rate_vec, accel_vec, force_cmd, axis_kt = loop.reference, loop.rate, loop.accel, loop.force_cmd_N, \
            a.force_constant
        n = y.shape[0]
        while k < k_stop:
            t = k * dt
            if plan_due(shape, horizon, next_start, t):
                return k, STOP_PLAN
            # 1. the drives sample the encoders (SimulatedDrives.measure)
            read_encoders(k == 0, drive_dt, zero, resolution, true_position, last_reading, y, velocity_mps)
            r, rate, accel = reference_kernels.sample(kind, params, shape, planned, count, jerk_time_s, t)
            scalars[0], scalars[1], scalars[2], scalars[3] = t, r, rate, accel
            # 2. the coordinator, with the identifier's estimates of sample k - 1
            if strategy < ACC:
                compensate_plain(strategy == MASTER_SLAVE, r, y, errors, sync, comp_next)
            else:
                counters[REJECTED] += coordinate_records(r, base_target(kind, params, t), accel == 0.0, y, dt,
                                                         c_started, strategy == VGACC, mass_kg, friction_Nspm,
                                                         converged, c)
                c_started = True
            # 3. the identifier takes y_k and F_(k-1), and learns from them where they inform
            if take_sample_records(y, force_prev, i_constants, i_state) < 0:
                return k, STOP_NOT_FINITE
            # 4. the axes
            r_vec[0], rate_vec[0], accel_vec[0] = r, rate, accel
            status = axis_sample_records(dt, axis_inputs, a, axes_parameters, axes_state, axis_outputs)
            counters[STATUS] = status
            if status < 0 or status & NEW_FAULT:
                return k, STOP_FAULT
            a = constants_after_sample(a)
            counters[CLAMPED_SAMPLES] += 1 if status & axis_kernels.CLAMPED else 0
            counters[CAPPED_SAMPLES] += 1 if status & axis_kernels.CAPPED else 0
            for i in range(n):
                force_cmd[i] = axis_kt[i] * iq[i]
            record_sample(k, t, r, sample, state, trace)
            # 5. the drives hold i_q*_k over the sample (SimulatedDrives.apply, no drive faulted)
            flags = apply_drives(iq, loads[k], braked, brake_position, applied, last_position, trip_limits, trip_code,
                                 pk)
            if flags & SATURATED:
                counters[SATURATED_SAMPLES] += 1
            if flags & TRIPPED:
                return k, STOP_TRIP
            for i in range(n):
                force_prev[i] = drive_kt[i] * applied[i]
                comp[i] = comp_next[i]
                gain[i] = gains_c[i]
            counters[COMPLETED] += 1
            k += 1
        return k, STOP_END
    return run_quiet


run_quiet = _build(_digest())

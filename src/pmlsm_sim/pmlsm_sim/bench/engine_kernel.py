"""The engine's sample loop, compiled: runs of samples in which nothing rare happens.

:meth:`pmlsm_sim.bench.engine.Engine.run` hands the loop to :func:`run_quiet` for as many
samples as it can. A *quiet* sample is one in which no move of the synchronised reference is
due to be planned, no fault is latched or being stopped and no mass change is due: since
2026-12-24 that includes the samples the identifier learns from (its RLS update, the map
to M and B, Eq. 16 and the re-arm watch are kernels, :func:`pmlsm_identification.kernels.
take_sample`: the ``sample_step`` and ``learn`` its Python path calls). Such a sample runs exactly the pure
pieces the engine's Python loop runs, in the same order and through the same kernels
(:mod:`pmlsm_coordinator.reference_kernels`, :func:`pmlsm_coordinator.kernels.coordinate`,
the identifier's ``take_sample``, :func:`pmlsm_axis.kernels.axis_sample`,
:func:`pmlsm_sim.plant.step_in_place`, :func:`pmlsm_sim.plant.trip_check`), so it gives
the same bits as that loop, and as the ROS graph, which calls the same kernels.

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

import numba
import numpy as np

import pmlsm_axis.kernels as axis_kernels
import pmlsm_coordinator.kernels as coordinator_kernels
import pmlsm_coordinator.reference_kernels as reference_kernels
import pmlsm_identification.kernels as identifier_kernels
import pmlsm_sim.encoder as encoder
import pmlsm_sim.plant as plant
from pmlsm_axis.kernels import NEW_FAULT, axis_sample
from pmlsm_coordinator.kernels import compensate_plain, coordinate
from pmlsm_coordinator.reference_kernels import base_target, plan_due
from pmlsm_identification.kernels import take_sample
from pmlsm_sim.encoder import quantize
from pmlsm_sim.plant import I_Q, X, step_in_place, trip_check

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


@numba.njit(cache=True)
def record(k: int, t: float, r: float, y: np.ndarray, state: np.ndarray, x_column: int, iq_column: int,
           iq_ref: np.ndarray, force: np.ndarray, compensation: np.ndarray, gain: np.ndarray, mass: np.ndarray,
           friction: np.ndarray, converged: np.ndarray, times: np.ndarray, references: np.ndarray,
           rows: np.ndarray, converged_rows: np.ndarray) -> None:
    """Sample ``k`` into the trace: t (s), r (m), and per axis into ``rows`` (its first index:
    :data:`RECORDED_ROWS`) the encoder position, the plant's true position and i_q (columns
    of ``state``), i_q* (A), thrust command (N), compensation (m), gain, M_hat (kg), B_hat
    (N*s/m); the converged flags into ``converged_rows``."""
    times[k] = t
    references[k] = r
    for i in range(y.shape[0]):
        rows[0, k, i] = y[i]
        rows[1, k, i] = state[i, x_column]
        rows[2, k, i] = state[i, iq_column]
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
    def run_quiet(k: int, k_stop: int, dt: float, drive_dt: float,
                  reference: tuple, axes_constants: tuple, axes_parameters: tuple, axes_state: tuple,
                  coordinator: tuple, ident: tuple, drives: tuple, loop: tuple, trace: tuple,
                  counters: np.ndarray, scalars: np.ndarray) -> tuple[int, int]:
        """Run samples ``k``, ``k + 1``, ... up to ``k_stop`` (excluded) while they are quiet
        (module docstring); returns (the sample it stopped at, STOP_*). The records are the
        pieces' own (ReferenceView, AxisConstants, AxisParameters, AxisState,
        CoordinatorKernel, the identifier's constants and state, DrivesKernel with
        PlantKernel), read by field name and updated in place;
        ``strategy`` is :data:`pmlsm_coordinator.kernels.STRATEGY_CODES`'s."""
        if len(digest) == 0:        # the closure's digest keys numba's cache (module docstring)
            return k, STOP_END
        # Each record's fields by name (a record whose fields moved still reads right).
        kind, params, shape, pieces = reference.kind, reference.params, reference.shape, reference.pieces
        count, jerk_time_s = reference.count, reference.jerk_time_s
        horizon, next_start = reference.plan_horizon_s, reference.next_start_s
        a = axes_constants
        use_obs, obs_started, use_ff, ff_alpha = a.observer_on, a.observer_started, a.load_feedforward, \
            a.feedforward_alpha
        vel_started, alpha, use_smc, law_started = a.velocity_started, a.velocity_alpha, a.smc, a.law_started
        phi, gamma, gain_o, axis_kt = a.phi, a.gamma, a.observer_gain, a.force_constant
        p = axes_parameters
        limits, law, monitor, enabled, drive = p.limits, p.law, p.monitor, p.enabled, p.drive
        s = axes_state
        observer, scratch, feedforward, velocity, last = (s.observer, s.observer_scratch, s.load_feedforward_N,
                                                          s.velocity_mps, s.last_position_m)
        clamped, z, surface, integral, saturated = s.clamped, s.z, s.surface, s.integral, s.saturated
        last_reference, armed, inside_for, outside_for = s.last_reference_m, s.armed, s.inside_for, s.outside_for
        since_step, fault, code, peak_error, new_fault = s.since_step, s.fault, s.code, s.peak_error_m, s.new_fault
        c = coordinator
        strategy, c_alpha, c_started, settings, axis_rows = (c.strategy, c.derivative_alpha, c.started, c.settings,
                                                             c.axis_parameters)
        good_m, good_b, good, conclusion, output_sets = c.good_mass, c.good_friction, c.good, c.conclusion, \
            c.output_sets
        area_w, moment_w, c_integral, c_derivative, c_last_sync = (c.area_weights, c.moment_weights, c.integral,
                                                                   c.derivative, c.last_sync)
        errors, sync, gains_c, comp_next = c.errors, c.synergistic, c.gains, c.compensation
        i_constants, i_state = ident
        mass_kg, friction_Nspm, converged = i_state.mass_kg, i_state.friction_Nspm, i_state.converged
        d = drives
        zero, resolution, last_reading, velocity_mps, loads = (d.zero_m, d.resolution_m, d.last_reading,
                                                               d.velocity_mps, d.loads_N)
        drive_kt, applied, last_position, trip_code, trip_limits = (d.force_constant, d.applied_iq_A,
                                                                    d.last_position, d.trip_code, d.trip_limits)
        pk = d.plant
        state, peak, lifted, spring_at_zero, kp = pk.state, pk.peak_current, pk.lifted, pk.spring_force_at_zero, \
            pk.kp_current
        ki_t, ell, flux, pi_over_tau, u_max = pk.ki_substep, pk.inductance, pk.flux, pk.pi_over_tau, pk.voltage_limit
        sub_ad, sub_bd, substeps, sw, over = pk.sub_ad, pk.sub_bd, pk.substeps, pk.sw, pk.over
        comp, gain, force_prev, y, force, target, iq, force_cmd, r_vec, rate_vec, accel_vec = loop
        times, references, rows, converged_rows = trace
        n = y.shape[0]
        while k < k_stop:
            t = k * dt
            if plan_due(shape, horizon, next_start, t):
                return k, STOP_PLAN
            # 1. the drives sample the encoders (SimulatedDrives.measure)
            quantize(state[:, X], zero, resolution, resolution, y)
            for i in range(n):
                velocity_mps[i] = (y[i] - last_reading[i]) / drive_dt if k else 0.0
                last_reading[i] = y[i]
            r, rate, accel = reference_kernels.sample(kind, params, shape, pieces, count, jerk_time_s, t)
            scalars[0], scalars[1], scalars[2], scalars[3] = t, r, rate, accel
            # 2. the coordinator, with the identifier's estimates of sample k - 1
            if strategy < 2:
                compensate_plain(strategy == 1, r, y, errors, sync, comp_next)
            else:
                counters[REJECTED] += coordinate(
                    r, base_target(kind, params, t), accel == 0.0, y, dt, c_alpha, c_started, strategy == 3,
                    strategy == 3, mass_kg, friction_Nspm, converged, settings, axis_rows, good_m, good_b, good,
                    conclusion, output_sets, area_w, moment_w, c_integral, c_derivative, c_last_sync, errors, sync,
                    gains_c, comp_next)
                c_started = True
            # 3. the identifier takes y_k and F_(k-1), and learns from them where they inform
            if take_sample(y, force_prev, i_constants, i_state) < 0:
                return k, STOP_NOT_FINITE
            # 4. the axes
            r_vec[0], rate_vec[0], accel_vec[0] = r, rate, accel
            status = axis_sample(dt, y, r_vec, rate_vec, accel_vec, comp, force_prev, r_vec, use_obs, obs_started,
                                 use_ff, ff_alpha, vel_started, alpha, use_smc, law_started, phi, gamma, gain_o,
                                 limits, law, monitor, enabled, drive, observer, scratch, feedforward, velocity,
                                 last, clamped, z, surface, integral, saturated, last_reference, armed, inside_for,
                                 outside_for, since_step, fault, code, peak_error, new_fault, force, target, iq)
            counters[STATUS] = status
            if status < 0 or status & NEW_FAULT:
                return k, STOP_FAULT
            obs_started = obs_started or use_obs
            vel_started = True
            law_started = law_started or use_smc
            counters[CLAMPED_SAMPLES] += 1 if status & axis_kernels.CLAMPED else 0
            counters[CAPPED_SAMPLES] += 1 if status & axis_kernels.CAPPED else 0
            for i in range(n):
                force_cmd[i] = axis_kt[i] * iq[i]
            record(k, t, r, y, state, X, I_Q, iq, force_cmd, comp, gain, mass_kg, friction_Nspm, converged, times,
                   references, rows, converged_rows)
            # 5. the drives hold i_q*_k over the sample (SimulatedDrives.apply, no drive faulted)
            for i in range(n):
                applied[i] = min(max(iq[i], -peak[i]), peak[i])
                last_position[i] = state[i, X]
            if step_in_place(lifted, applied, loads[k], spring_at_zero, peak, kp, ki_t, ell, flux, pi_over_tau,
                             u_max, sub_ad, sub_bd, substeps, sw, state, over):
                counters[SATURATED_SAMPLES] += 1
            if trip_check(state, peak, trip_limits, trip_code):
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

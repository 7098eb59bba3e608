"""In-process engine: every pure piece of the bench in one loop, no middleware.

It runs exactly the timing of the ROS graph, so it is both the fast tool for sweeps and the
oracle the graph is checked against. At sample k (t_k = k T_s):

1. the drives sample the encoders: y_k (and the currents);
2. the coordinator takes y_k, r_k and the identifier's estimates *of sample k-1*, and
   computes the compensation c_(k+1) for the next sample (it acts one sample late, so the
   axes never wait for it);
3. the identifier takes y_k and the thrust F_(k-1) the drives held since t_(k-1) (k_t i_q*
   within the drive's current limit, as the drive state reports it);
4. each axis takes y_k, r_k (and its derivatives), c_k and F_(k-1) (its observer's input),
   and sends i_q*_k;
5. the drives hold i_q*_k over [t_k, t_(k+1)) with their 20 kHz current loops, under the
   load force of sample k: the state moves to sample k+1.

Step 4 acts on the sample it answers without delay (the controller is assumed to compute
within the sample, as RT-LAB does within its 1 ms); steps 2-3 run beside step 4.

Faults (the same pure code as the nodes): soft limits, following-error supervision and the
quick stop of a faulted axis live in :class:`~pmlsm_axis.axis.AxisController`; the drives'
trips (overcurrent, a motor state no longer finite) in :class:`~pmlsm_sim.drives.SimulatedDrives`.
When an axis faults or a drive trips at sample k the engine does what the coordinator node
does on the fault report (the hold policy of :mod:`pmlsm_msgs_py.core.protocol`): from sample k + 1 on
every axis is held at its position of sample k (the graph
learns of the fault a few samples later, through /pmlsm/faults, so faulted runs agree with
the graph in behaviour, not sample for sample). The coordinator node also moves the held
position of an axis that is being stopped to where it stops, and rejoins the axes after a
reset; the engine resets nothing, and a stopping axis ignores its setpoint, so that
changes nothing here.
"""
from __future__ import annotations

import sys
import time
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from pmlsm_axis.axis import AxisConfig, AxisController
from pmlsm_coordinator.coupling import Coordinator, CoordinatorConfig, coordinated_reference, synchronised
from pmlsm_coordinator.metrics import axis_metrics
from pmlsm_coordinator.profile import target_position
from pmlsm_coordinator.reference import plain_positions
from pmlsm_coordinator.reference_kernels import plan_due
from pmlsm_identification.identifier import MoverIdentifier
from pmlsm_msgs_py.core.protocol import held_setpoint
from pmlsm_sim.bench import engine_kernel
from pmlsm_sim.bench.engine_kernel import RECORDED_ROWS, record
from pmlsm_sim.bench.scenario import Scenario
from pmlsm_sim.bench.errors import InputError

@dataclass
class Trace:
    """Every sample of a run (SI units), shape (T,) or (T, N)."""

    t: np.ndarray
    reference: np.ndarray
    position: np.ndarray
    true_position: np.ndarray
    iq_ref: np.ndarray
    force_cmd: np.ndarray
    iq: np.ndarray
    compensation: np.ndarray
    gain: np.ndarray
    mass_hat: np.ndarray
    friction_hat: np.ndarray
    converged: np.ndarray

    @classmethod
    def empty(cls, n_samples: int, n_axes: int) -> 'Trace':
        def z(*shape, dtype=float):
            return np.zeros(shape, dtype=dtype)
        return cls(t=z(n_samples), reference=z(n_samples), position=z(n_samples, n_axes),
                   true_position=z(n_samples, n_axes), iq_ref=z(n_samples, n_axes),
                   force_cmd=z(n_samples, n_axes), iq=z(n_samples, n_axes),
                   compensation=z(n_samples, n_axes), gain=z(n_samples, n_axes),
                   mass_hat=z(n_samples, n_axes), friction_hat=z(n_samples, n_axes),
                   converged=z(n_samples, n_axes, dtype=bool))


@dataclass
class RunResult:
    """A finished run: the scenario, every sample, the metrics and the cost."""

    scenario: Scenario
    trace: Trace
    metrics: dict
    wall_s: float
    extra: dict = field(default_factory=dict)


def axis_configs(sc: Scenario) -> list[AxisConfig]:
    """The position loop settings of every axis: nominal catalogue models, the tuning, the
    soft limits, the following-error window and the quick stop."""
    return [AxisConfig(controller=sc.controller, nominal_mass_kg=m.mass_kg,
                       nominal_friction_Nspm=m.viscous_friction_Nspm, force_constant_NpA=m.force_constant_NpA,
                       peak_current_A=m.peak_current_A, velocity_cutoff_hz=sc.velocity_cutoff_hz,
                       observer=sc.observer,
                       smc=sc.smc, pid=sc.pid, soft_limits=sc.soft_limits, following_error=sc.following_error,
                       quick_stop=sc.quick_stop) for m in sc.nominal_motors]


def coordinator_config(sc: Scenario) -> CoordinatorConfig:
    return CoordinatorConfig(strategy=sc.strategy, coupling=sc.coupling, fuzzy=sc.fuzzy,
                             estimate_bounds=sc.estimate_bounds, sync=sc.sync)


def force_limits(sc: Scenario) -> np.ndarray:
    """k_t I_peak of every axis's catalogue motor, N."""
    return np.array([m.force_constant_NpA * m.peak_current_A for m in sc.nominal_motors])


def setpoint_reference(sc: Scenario, coordinator: Coordinator | None = None):
    """The reference the coordinator sends to the axes in this scenario: the scenario's own,
    synchronised for ``acc`` and ``vgacc`` (:mod:`pmlsm_coordinator.profile`); its moves are
    planned with the masses ``coordinator`` knows at the time (without one: the nominal
    masses, as a run with no accepted estimate has)."""
    mass = np.array([m.mass_kg for m in sc.nominal_motors])
    return coordinated_reference(coordinator_config(sc), sc.make_reference(), force_limits(sc), mass, coordinator)


def metrics_document(sc: Scenario, trace: Trace, engine: str, wall_s: float,
                     mass_hat: np.ndarray, friction_hat: np.ndarray) -> dict:
    """The ``metrics.json`` document (stable schema, read by other tools)."""
    # Errors are judged against the plain reference, also where the coordinator shaped it.
    shaped = synchronised(coordinator_config(sc))
    reference = sc.make_reference()
    plain = plain_positions(reference, trace.t) if shaped else trace.reference
    per_axis = axis_metrics(trace.t, plain, trace.position, reference.segments(sc.duration_s),
                            sc.metrics)
    axes = []
    for name, row, m_hat, b_hat in zip(sc.axis_names, per_axis, mass_hat, friction_hat):
        axes.append({'name': name, **row,
                     'M_hat_kg': float(m_hat) if np.isfinite(m_hat) else None,
                     'B_hat_Nspm': float(b_hat) if np.isfinite(b_hat) else None})
    return {'scenario': sc.name, 'engine': engine, 'strategy': sc.strategy, 'duration_s': sc.duration_s,
            'wall_s': wall_s, 'realtime_factor': sc.duration_s / wall_s if wall_s > 0 else None, 'axes': axes}


class Engine:
    """Runs one scenario in-process; :meth:`run` returns a :class:`RunResult`."""

    def __init__(self, scenario: Scenario) -> None:
        sc = self.scenario = scenario
        n = sc.axes
        self.n_samples = int(round(sc.duration_s / sc.sample_time_s))
        self.drives = sc.cabinet().drives(self.n_samples, sc.sample_time_s, sc.quick_stop)
        self.axes = AxisController(axis_configs(sc))
        nominal_mass = np.array([m.mass_kg for m in sc.nominal_motors])
        nominal_friction = np.array([m.viscous_friction_Nspm for m in sc.nominal_motors])
        self.identifier = MoverIdentifier(n, sc.identification, nominal_mass, nominal_friction)
        self.coordinator = Coordinator(coordinator_config(sc), nominal_mass, nominal_friction, force_limits(sc))
        self.reference = setpoint_reference(sc, self.coordinator)

    def run(self, progress: bool = False, compiled: bool = True) -> RunResult:
        """Run the scenario; every sample goes through the Python loop with ``compiled``
        false, else the quiet stretches go through the compiled loop
        (:mod:`.engine_kernel`; the same bits, tested)."""
        sc, n_samples = self.scenario, self.n_samples
        n = sc.axes
        # The per-axis float fields are views of one block, so that record() fills a sample in one call.
        rows = np.zeros((len(RECORDED_ROWS), n_samples, n))
        self.trace = trace = Trace(t=np.zeros(n_samples), reference=np.zeros(n_samples),
                                   converged=np.zeros((n_samples, n), dtype=bool), **dict(zip(RECORDED_ROWS, rows)))
        # The trace's arrays as record() takes them (engine_kernel.TraceArrays' fields).
        self._trace_fields = (trace.t, trace.reference, rows, trace.converged)
        self._comp = np.zeros(n)
        self._gain = np.ones(n)
        self._force_prev = np.zeros(n)
        self._hold = None           # after a fault: the positions every axis is held at, m
        self._faults: list[dict] = []
        self._trips_seen = 0
        self.compiled_samples = 0
        self.compiled_stops: Counter[str] = Counter()      # why each compiled stretch stopped
        start = time.perf_counter()
        report_every = max(n_samples // 20, 1)
        k = 0
        while k < n_samples:
            stop = min(n_samples, (k // report_every + 1) * report_every)
            if compiled and self._quiet_possible() and self._quiet_next(k):
                k = self._compiled_stretch(k, stop)
            if k < stop:
                self._python_sample(k)
                k += 1
            if progress and k % report_every == 0:
                print(f'\r{sc.name}: {100 * k // n_samples:3d} %', end='', file=sys.stderr, flush=True)
        wall = time.perf_counter() - start
        if progress:
            print(f'\r{sc.name}: done in {wall:.2f} s', file=sys.stderr)
        ident, axes, faults = self.identifier, self.axes, self._faults
        doc = metrics_document(sc, trace, 'engine', wall, ident.mass_kg, ident.friction_Nspm)
        doc['faults'] = faults
        extra = {'saturated_samples': self.drives.plant.saturated_samples,
                 'identifier_rearms': ident.rearms.tolist(),
                 'identifier_converged': ident.converged.tolist(), 'stiffness_hat_Npm': ident.stiffness_Npm.tolist(),
                 'faults': faults, 'soft_limit_braking_samples': axes.limits.braking_samples,
                 'soft_limit_clamped_samples': axes.limits.clamped_samples,
                 'compiled_samples': self.compiled_samples}
        return RunResult(sc, trace, doc, wall, extra)

    # -- one sample in Python ----------------------------------------------------------------

    def _python_sample(self, k: int) -> None:
        """Sample k through the pieces' Python methods (steps 1-5 of the module docstring)."""
        dt = self.scenario.sample_time_s
        t = k * dt
        drives, axes, ident, coord = self.drives, self.axes, self.identifier, self.coordinator
        y, _, _ = drives.measure()
        r, r_rate, r_accel = self.reference.sample(t)
        # The identifier has not yet taken sample k: its estimates are those of sample k-1.
        comp_next = coord.update(t, dt, r, y, ident.mass_kg, ident.friction_Nspm, ident.converged,
                                 target_position(self.reference, t), r_accel)
        ident.update(t, dt, y, self._force_prev)
        comp = self._comp
        if self._hold is not None:
            r, r_rate, r_accel, comp = held_setpoint(self._hold)
        # The axes' observers take the thrust the drives report having held, as in the graph.
        iq_ref = axes.update(t, dt, y, r, r_rate, r_accel, comp, None, self._force_prev)
        self._after_axes(k, t, y, r, iq_ref, comp, comp_next)

    def _after_axes(self, k: int, t: float, y: np.ndarray, r: float, iq_ref: np.ndarray, comp: np.ndarray,
                    comp_next: np.ndarray) -> None:
        """Sample k from the axes' commands on: the fault reports, the trace, the drives' step."""
        sc, axes, drives = self.scenario, self.axes, self.drives
        force_cmd = axes.force_constant * iq_ref
        faults = self._faults
        if np.count_nonzero(axes.faulted) > len(faults):          # some axis has just faulted
            for i in np.flatnonzero(axes.faulted):
                if not any(f['axis'] == sc.axis_names[i] for f in faults):
                    faults.append({'source': 'axis', 'axis': sc.axis_names[i], 'code': axes.monitor.code[i],
                                   'sample': k, 'peak_error_m': float(axes.monitor.peak_error_m[i])})
            if self._hold is None:
                self._hold = y.copy()
        ident = self.identifier
        # the true position and i_q of sample k, before the drives step; the gains that went into c_k
        record(k, t, r, (y, iq_ref, force_cmd, comp, self._gain, ident.mass_kg, ident.friction_Nspm, ident.converged),
               drives.plant.state, self._trace_fields)
        drives.apply(iq_ref)
        self._after_step(comp_next)

    def _after_step(self, comp_next: np.ndarray) -> None:
        """The end of a sample: the drives' trips, what the next sample starts from."""
        sc, drives = self.scenario, self.drives
        if len(drives.trips) > self._trips_seen:                  # a drive tripped (physical fault)
            for trip in drives.trips[self._trips_seen:]:
                self._faults.append({'source': 'drive', 'axis': sc.axis_names[trip['axis']], 'code': trip['code'],
                                     'sample': trip['sample'], 'message': trip['message']})
            self._trips_seen = len(drives.trips)
            if self._hold is None:
                self._hold = drives.plant.position_m.copy()
        self._force_prev = drives.force_constant * drives.applied_iq_A      # what the drive state reports
        self._comp = comp_next if self._hold is None else held_setpoint(self._hold)[3]
        self._gain = self.coordinator.gains

    # -- quiet stretches, compiled ---------------------------------------------------------------

    def _quiet_possible(self) -> bool:
        """No fault latched or being stopped, no drive faulted, the identifier's sample time."""
        drives, axes = self.drives, self.axes
        cfg = self.identifier.config
        dt = self.scenario.sample_time_s
        return (self._hold is None and not self._faults and not drives.faulted.any() and not drives.braked.any()
                and not axes.monitor.fault.any() and not axes.quick_stop.active.any()
                and abs(dt - cfg.sample_time_s) <= 1e-3 * cfg.sample_time_s)

    def _quiet_next(self, k: int) -> bool:
        """Whether sample k can start in the compiled loop (each entry costs about 20 us, a
        third of a Python sample): no move is planned at it (the test the loop makes)."""
        view = self.reference.view()
        return not plan_due(view.shape, view.plan_horizon_s, view.next_start_s, k * self.scenario.sample_time_s)

    def _compiled_stretch(self, k: int, stop: int) -> int:
        """Run samples k.. (before ``stop`` and the next mass change) through
        :func:`.engine_kernel.run_quiet`; take back what it did; finish a sample it stopped
        within. Returns the first sample not run. Each piece hands the loop its arrays as a
        named record and takes the loop's results back through its own methods."""
        drives, axes, ident, coord = self.drives, self.axes, self.identifier, self.coordinator
        dt, n = self.scenario.sample_time_s, self.scenario.axes
        change = drives.next_mass_change_sample
        if change is not None:
            stop = min(stop, change)
        if stop <= k:
            return k
        drives_k = drives.begin_compiled(k)
        if drives_k is None:
            return k
        # Fresh arrays where the Python loop rebinds its own each sample (none is shared).
        self._comp, self._gain, self._force_prev = (np.array(a, dtype=float) for a in
                                                    (self._comp, self._gain, self._force_prev))
        coord_k = coord.begin_compiled(dt)
        y, force, target, iq, force_cmd = (np.zeros(n) for _ in range(5))
        loop = engine_kernel.LoopArrays(self._comp, self._gain, self._force_prev, y, force, target, iq, force_cmd,
                                        np.zeros(1), np.zeros(1), np.zeros(1), np.zeros(6, dtype=np.int64),
                                        np.zeros(4))
        counters, scalars = loop.counters, loop.scalars
        pieces = engine_kernel.Pieces(self.reference.view(), axes.compiled_constants(dt), axes.parameters, axes.state,
                                      coord_k, ident.constants, ident.state, drives_k)
        k_end, why = engine_kernel.run_quiet(k, stop, dt, drives.sample_time_s, pieces, loop,
                                             engine_kernel.TraceArrays(*self._trace_fields))
        completed = int(counters[engine_kernel.COMPLETED])
        self.compiled_stops[engine_kernel.STOP_NAMES[why]] += 1
        within = why in (engine_kernel.STOP_FAULT, engine_kernel.STOP_TRIP)
        reached = completed + (1 if within or why == engine_kernel.STOP_NOT_FINITE else 0)  # coordinator ran
        axes_done = completed + (1 if why == engine_kernel.STOP_TRIP else 0)   # the axes finished these
        self.compiled_samples += axes_done
        # What the Python methods would have counted and kept (the identifier counts its own).
        drives.end_compiled(completed, reached, why == engine_kernel.STOP_TRIP)
        coord.end_compiled(coord_k, reached > 0, int(counters[engine_kernel.REJECTED]))
        comp_next = coord_k.compensation
        drives.plant.saturated_samples += int(counters[engine_kernel.SATURATED_SAMPLES])
        if axes_done:
            axes.account(axes_done, int(counters[engine_kernel.CLAMPED_SAMPLES]),
                         int(counters[engine_kernel.CAPPED_SAMPLES]))
            if why != engine_kernel.STOP_FAULT:
                axes.quiet_outputs(force, target, iq)
        if why == engine_kernel.STOP_NOT_FINITE:
            raise InputError('position_m and force_N must be finite arrays of one value per axis')
        if why == engine_kernel.STOP_FAULT:
            status = int(counters[engine_kernel.STATUS])
            if status < 0:
                # builtin: the compiled loop gave the axes a sample they refuse: the loop itself is wrong
                raise RuntimeError(f'sample {k_end}: the axes refused a sample the compiled loop gave them '
                                   f'(status {status})')
            t, r = float(scalars[0]), float(scalars[1])
            iq_ref = axes.finish(status, dt, force, target, iq)
            self._after_axes(k_end, t, y, r, iq_ref, self._comp, comp_next.copy())
            return k_end + 1
        if why == engine_kernel.STOP_TRIP:
            self._after_step(comp_next.copy())
            return k_end + 1
        return k_end

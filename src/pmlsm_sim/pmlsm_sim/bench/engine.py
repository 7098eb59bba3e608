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
does on the fault report (the hold policy of :mod:`pmlsm_msgs_py.protocol`): from sample k + 1 on
every axis is held at its position of sample k (the graph
learns of the fault a few samples later, through /pmlsm/faults, so faulted runs agree with
the graph in behaviour, not sample for sample).
"""
from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field

import numba
import numpy as np

from pmlsm_axis.axis import AxisConfig, AxisController
from pmlsm_coordinator.coupling import CoordinatorConfig, Coordinator, coordinated_reference, synchronised
from pmlsm_coordinator.metrics import axis_metrics
from pmlsm_coordinator.profile import target_position
from pmlsm_identification.identifier import MoverIdentifier
from pmlsm_msgs_py.protocol import held_setpoint

from ..drives import SimulatedDrives
from ..plant import I_Q, X
from .scenario import Scenario

#: The per-axis float fields of a :class:`Trace` in the order of the engine's recording block.
RECORDED_ROWS = ('position', 'true_position', 'iq', 'iq_ref', 'force_cmd', 'compensation', 'gain', 'mass_hat',
                 'friction_hat')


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


@numba.njit(cache=True)
def _record(k: int, t: float, r: float, y: np.ndarray, state: np.ndarray, x_column: int, iq_column: int,
            iq_ref: np.ndarray, force: np.ndarray, compensation: np.ndarray, gain: np.ndarray, mass: np.ndarray,
            friction: np.ndarray, converged: np.ndarray, times: np.ndarray, references: np.ndarray,
            rows: np.ndarray, converged_rows: np.ndarray) -> None:
    """Sample ``k`` into the trace: t (s), r (m), and per axis into ``rows`` (its first index:
    :data:`RECORDED_ROWS`) the encoder position, the plant's true position and i_q (columns
    of ``state``), i_q* (A), thrust command (N), compensation (m), gain, M_hat (kg), B_hat
    (N*s/m); the converged flags into ``converged_rows`` (one call instead of twelve numpy
    row assignments)."""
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
    plain = np.array([reference.sample(t)[0] for t in trace.t]) if shaped else trace.reference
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
        self.drives = SimulatedDrives.from_cabinet(sc.cabinet(), self.n_samples, sc.sample_time_s, sc.quick_stop)
        self.axes = AxisController(axis_configs(sc))
        nominal_mass = np.array([m.mass_kg for m in sc.nominal_motors])
        nominal_friction = np.array([m.viscous_friction_Nspm for m in sc.nominal_motors])
        self.identifier = MoverIdentifier(n, sc.identification, nominal_mass, nominal_friction)
        self.coordinator = Coordinator(coordinator_config(sc), nominal_mass, nominal_friction, force_limits(sc))
        self.reference = setpoint_reference(sc, self.coordinator)

    def run(self, progress: bool = False) -> RunResult:
        sc, n_samples, dt = self.scenario, self.n_samples, self.scenario.sample_time_s
        n = sc.axes
        drives, axes, ident, coord = self.drives, self.axes, self.identifier, self.coordinator
        plant = drives.plant
        # The per-axis float fields are views of one block, so that _record fills a sample in one call.
        rows = np.zeros((len(RECORDED_ROWS), n_samples, n))
        trace = Trace(t=np.zeros(n_samples), reference=np.zeros(n_samples),
                      converged=np.zeros((n_samples, n), dtype=bool), **dict(zip(RECORDED_ROWS, rows)))
        comp = np.zeros(n)
        gain = np.ones(n)
        force_prev = np.zeros(n)
        hold = None                 # after a fault: the positions every axis is held at, m
        faults: list[dict] = []
        trips_seen = 0
        start = time.perf_counter()
        report_every = max(n_samples // 20, 1)
        for k in range(n_samples):
            t = k * dt
            y, _, _ = drives.measure()
            r, r_rate, r_accel = self.reference.sample(t)
            # The identifier has not yet taken sample k: its estimates are those of sample k-1.
            comp_next = coord.update(t, dt, r, y, ident.mass_kg, ident.friction_Nspm, ident.converged,
                                     target_position(self.reference, t), r_accel)
            ident.update(t, dt, y, force_prev)
            if hold is not None:
                r, r_rate, r_accel, comp = held_setpoint(hold)
            # The axes' observers take the thrust the drives report having held, as in the graph.
            iq_ref = axes.update(t, dt, y, r, r_rate, r_accel, comp, None, force_prev)
            force_cmd = axes.force_constant * iq_ref
            if np.count_nonzero(axes.faulted) > len(faults):          # some axis has just faulted
                for i in np.flatnonzero(axes.faulted):
                    if not any(f['axis'] == sc.axis_names[i] for f in faults):
                        faults.append({'source': 'axis', 'axis': sc.axis_names[i], 'code': axes.monitor.code[i],
                                       'sample': k,
                                       'peak_error_m': float(axes.monitor.peak_error_m[i])})
                if hold is None:
                    hold = y.copy()

            # the true position and i_q of sample k, before the drives step; the gains that went into c_k
            _record(k, t, r, y, plant.state, X, I_Q, iq_ref, force_cmd, comp, gain, ident.mass_kg,
                    ident.friction_Nspm, ident.converged, trace.t, trace.reference, rows, trace.converged)

            drives.apply(iq_ref)
            if len(drives.trips) > trips_seen:                        # a drive tripped (physical fault)
                for trip in drives.trips[trips_seen:]:
                    faults.append({'source': 'drive', 'axis': sc.axis_names[trip['axis']], 'code': trip['code'],
                                   'sample': trip['sample'], 'message': trip['message']})
                trips_seen = len(drives.trips)
                if hold is None:
                    hold = drives.plant.position_m.copy()
            force_prev = drives.force_constant * drives.applied_iq_A      # what the drive state reports
            comp = comp_next if hold is None else held_setpoint(hold)[3]     # update() returns new arrays
            gain = coord.gains
            if progress and (k + 1) % report_every == 0:
                print(f'\r{sc.name}: {100 * (k + 1) // n_samples:3d} %', end='', file=sys.stderr, flush=True)
        wall = time.perf_counter() - start
        if progress:
            print(f'\r{sc.name}: done in {wall:.2f} s', file=sys.stderr)
        doc = metrics_document(sc, trace, 'engine', wall, ident.mass_kg, ident.friction_Nspm)
        doc['faults'] = faults
        extra = {'saturated_samples': plant.saturated_samples, 'identifier_rearms': ident.rearms.tolist(),
                 'identifier_converged': ident.converged.tolist(), 'stiffness_hat_Npm': ident.stiffness_Npm.tolist(),
                 'faults': faults, 'soft_limit_braking_samples': axes.limits.braking_samples,
                 'soft_limit_clamped_samples': axes.limits.clamped_samples}
        return RunResult(sc, trace, doc, wall, extra)

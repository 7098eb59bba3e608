"""The channels a viewer plots beside the raw topics, computed from the graph's messages.

Per axis i, at the sample of each drive state (``/pmlsm/view/<axis>``, JSON):

* ``e_um``: e_i = r(t) - y_i against the *plain* reference r(t) (the scenario's square wave or
  step, not the synchronised move the coordinator sends), um: how far the axis is from
  where it is meant to be;
* ``E_um``, ``gain``: the synergistic error E_i = e_i - e_(i+1) (um) and the coupling gain
  g_i, from the coordinator's newest status;
* ``M_hat_kg``, ``B_hat_Nspm``, ``converged``: the identifier's newest estimates, beside
  ``M_nominal_kg`` and ``B_nominal_Nspm``, the catalogue values they are compared with.

What the graph is (its axes, nominal models, reference and sample time) is read from the
coordinator's parameters (:meth:`GraphDescription.from_parameters`), so a viewer started
beside any running graph needs no scenario file.
"""
from __future__ import annotations

import json
from dataclasses import dataclass

from pmlsm_coordinator.reference import reference_fields, reference_from
from pmlsm_msgs_py.contract.views import CoordinatorStatus, DriveState, Estimates, sample_index

#: The fields of a derived message, with their units (the JSON schema's descriptions).
FIELDS = {'t_s': 's, the sample time', 'y_mm': 'mm, encoder position', 'r_mm': 'mm, the plain reference',
          'e_um': 'um, e_i = r - y_i against the plain reference',
          'E_um': 'um, E_i = e_i - e_(i+1) (coordinator status)', 'gain': 'coupling gain g_i',
          'M_hat_kg': 'kg, identified mass', 'M_nominal_kg': 'kg, catalogue mass',
          'B_hat_Nspm': 'N*s/m, identified viscous friction', 'B_nominal_Nspm': 'N*s/m, catalogue friction',
          'converged': '1 once the estimate is frozen (Eq. 16), else 0'}

#: The coordinator parameters a description is read from.
DESCRIPTION_PARAMETERS = ('axes', 'nominal_mass_kg', 'nominal_friction_Nspm', 'sample_time_s',
                          *(f'reference.{name}' for name in reference_fields()))


def derived_topic(axis: str) -> str:
    return f'/pmlsm/view/{axis}'


def json_schema() -> bytes:
    """The JSON schema of a derived message (Foxglove's ``jsonschema`` encoding)."""
    return json.dumps({'type': 'object', 'title': 'pmlsm axis view',
                       'properties': {k: {'type': 'number', 'description': d} for k, d in FIELDS.items()}}).encode()


@dataclass(frozen=True)
class GraphDescription:
    """What a viewer needs to know of the graph: axis names in ring order, each axis's
    nominal mass (kg) and friction (N*s/m), the reference's parameters and the sample time (s)."""

    axes: tuple[str, ...]
    nominal_mass_kg: tuple[float, ...]
    nominal_friction_Nspm: tuple[float, ...]
    reference: dict
    sample_time_s: float

    @classmethod
    def from_parameters(cls, values: dict[str, object]) -> GraphDescription:
        """From the coordinator's parameters (:data:`DESCRIPTION_PARAMETERS`)."""
        reference = {k.split('.', 1)[1]: v for k, v in values.items() if k.startswith('reference.')}
        return cls(tuple(values['axes']), tuple(float(v) for v in values['nominal_mass_kg']),
                   tuple(float(v) for v in values['nominal_friction_Nspm']), reference,
                   float(values['sample_time_s']))


class DerivedChannels:
    """Keeps the newest coordinator status and estimates; turns each drive state into one
    derived message per axis (:meth:`on_drive_state`)."""

    def __init__(self, description: GraphDescription) -> None:
        self.description = description
        self.plain = reference_from(description.reference)
        self._status: CoordinatorStatus | None = None
        self._estimates: Estimates | None = None

    def on_status(self, status: CoordinatorStatus) -> None:
        self._status = status

    def on_estimates(self, estimates: Estimates) -> None:
        self._estimates = estimates

    def on_drive_state(self, state: DriveState) -> dict[str, dict[str, float]]:
        """Per axis (by name) its derived values at the state's sample."""
        d = self.description
        t = sample_index(state.stamp_ns, d.sample_time_s) * d.sample_time_s
        r = self.plain.sample(t)[0]
        out = {}
        for i, axis in enumerate(d.axes):
            if axis not in state.names:
                continue
            y = float(state.position_m[state.names.index(axis)])
            values = {'t_s': t, 'y_mm': y * 1e3, 'r_mm': r * 1e3, 'e_um': (r - y) * 1e6,
                      'M_nominal_kg': d.nominal_mass_kg[i], 'B_nominal_Nspm': d.nominal_friction_Nspm[i]}
            status = self._status
            if status is not None and axis in status.names:
                j = status.names.index(axis)
                values['E_um'] = float(status.synergistic_m[j]) * 1e6
                values['gain'] = float(status.gains[j])
            estimates = self._estimates
            if estimates is not None and axis in estimates.names:
                j = estimates.names.index(axis)
                values.update(M_hat_kg=float(estimates.mass_kg[j]), B_hat_Nspm=float(estimates.friction_Nspm[j]),
                              converged=1.0 if estimates.converged[j] else 0.0)
            out[axis] = values
        return out

"""Motor and drive parameters of the simulated PMLSMs, in SI units.

The paper (Li et al. 2021) does not publish its motors' data, only that they are PMLSMs on
commercial current drives with 1 um incremental encoders. The default three motors are
therefore representative of mid-size ironcore PMLSMs from manufacturers' catalogues
(continuous thrust 150-250 N, peak about 600 N): mover mass including carriage 4.6-5.9 kg,
viscous friction of the guide 12-18.5 N*s/m, force constant 48-52 N/A, phase resistance
about 3 Ohm, synchronous inductance about 15 mH, pole pitch 16 mm, peak current 12 A, on a
320 V DC bus. They differ slightly, as three real axes of one line do, so that the
coordination has something to do.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from pmlsm_msgs_py.core.spec import check_fields, param
from pmlsm_sim.errors import SimConfigError


def _check_range(owner: str, name: str, value: float, low: float, high: float) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and low <= value <= high):
        raise SimConfigError(f'{owner}.{name} = {value!r} is outside the allowed range [{low}, {high}]')


@dataclass(frozen=True)
class MotorParams:
    """One PMLSM with its mover, in SI units.

    Attributes:
        name: axis name used on topics and in reports (e.g. ``axis1``).
        mass_kg: moving mass M (mover and carriage), kg.
        viscous_friction_Nspm: viscous friction coefficient B, N*s/m.
        force_constant_NpA: thrust constant k_t = 3/2 * pi/tau * psi_f (Eq. 3), N/A.
        resistance_ohm: phase winding resistance R_s, Ohm.
        inductance_H: synchronous inductance L_d = L_q (non-salient mover), H.
        pole_pitch_m: permanent magnet pole pitch tau (the paper's p), m.
        peak_current_A: drive's peak q-axis current, A.
        bus_voltage_V: drive's DC bus voltage, V; the dq voltage limit is U_dc / sqrt(3).
    """

    name: str = param(unit='', description='axis name used on topics and in reports')
    mass_kg: float = param(unit='kg', low=0.05, high=1000.0, description='moving mass M (mover and carriage)')
    viscous_friction_Nspm: float = param(unit='N*s/m', low=0.0, high=1e4, description='viscous friction '
                                         'coefficient B')
    force_constant_NpA: float = param(unit='N/A', low=0.1, high=1e4, description='thrust constant k_t')
    resistance_ohm: float = param(3.0, 'Ohm', 1e-3, 1e3, 'phase winding resistance R_s')
    inductance_H: float = param(15e-3, 'H', 1e-6, 10.0, 'synchronous inductance L_d = L_q')
    pole_pitch_m: float = param(16e-3, 'm', 1e-4, 1.0, 'magnet pole pitch tau')
    peak_current_A: float = param(12.0, 'A', 0.01, 1e4, "drive's peak q-axis current")
    bus_voltage_V: float = param(320.0, 'V', 1.0, 1e4, "drive's DC bus voltage (dq limit U_dc / sqrt(3))")

    def __post_init__(self) -> None:
        check_fields(self, f'motor {self.name!r}', SimConfigError)

    @property
    def flux_linkage_Wb(self) -> float:
        """Magnet flux linkage psi_f from k_t = 3/2 * pi/tau * psi_f (Eq. 3), Wb."""
        return self.force_constant_NpA * self.pole_pitch_m / (1.5 * math.pi)

    @property
    def electrical_rate_radpm(self) -> float:
        """pi/tau: electrical angle per metre of travel, rad/m (Eq. 1)."""
        return math.pi / self.pole_pitch_m

    @property
    def voltage_limit_V(self) -> float:
        """Largest dq voltage magnitude the inverter can apply (SVPWM linear range), V."""
        return self.bus_voltage_V / math.sqrt(3.0)

    @property
    def peak_force_N(self) -> float:
        """Thrust at peak current, N."""
        return self.force_constant_NpA * self.peak_current_A

    def replace(self, **changes: Any) -> 'MotorParams':
        """Return a copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)


@dataclass(frozen=True)
class CurrentLoopParams:
    """The drive's dq PI current regulator (i_d* = 0), as on the paper's commercial drives.

    Attributes:
        rate_hz: current loop (PWM) frequency, Hz; the paper's drives run at 20 kHz.
        bandwidth_hz: closed-loop bandwidth the PI gains are tuned for by pole-zero
            cancellation (K_p = L*w_c, K_i = R*w_c), Hz.
    """

    rate_hz: float = param(20_000.0, 'Hz', 1_000.0, 1e6, 'current loop (PWM) frequency (the paper: 20 kHz)')
    bandwidth_hz: float = param(1_000.0, 'Hz', 10.0, 2.5e5, 'closed-loop bandwidth of the PI gains, at most '
                                'rate_hz / 4')

    def __post_init__(self) -> None:
        check_fields(self, 'current_loop', SimConfigError)
        if self.bandwidth_hz > self.rate_hz / 4.0:
            raise SimConfigError(f'current_loop.bandwidth_hz = {self.bandwidth_hz!r} is above rate_hz / 4 = '
                                 f'{self.rate_hz / 4.0:g} Hz')


PAPER_BENCH_MOTORS: tuple[MotorParams, ...] = (
    MotorParams('axis1', mass_kg=4.6, viscous_friction_Nspm=12.0, force_constant_NpA=48.0,
                resistance_ohm=2.9, inductance_H=14.5e-3),
    MotorParams('axis2', mass_kg=5.2, viscous_friction_Nspm=15.0, force_constant_NpA=50.0,
                resistance_ohm=3.0, inductance_H=15.0e-3),
    MotorParams('axis3', mass_kg=5.9, viscous_friction_Nspm=18.5, force_constant_NpA=52.0,
                resistance_ohm=3.2, inductance_H=15.5e-3),
)


def bench_motors(count: int) -> list[MotorParams]:
    """Return ``count`` motors: the three bench motors repeated, renamed axis1..axisN.

    Beyond three axes the pattern repeats with a small deterministic spread of mass and
    friction (+-4 %) so that no two axes of a long line are identical.
    """
    if not isinstance(count, int) or count < 2:
        raise SimConfigError(f'axes = {count!r} is outside the allowed range [2, 1000]')
    motors = []
    for i in range(count):
        base = PAPER_BENCH_MOTORS[i % 3]
        spread = 1.0 + 0.04 * math.sin(1.7 * (i // 3)) if i >= 3 else 1.0
        motors.append(base.replace(name=f'axis{i + 1}', mass_kg=base.mass_kg * spread,
                                   viscous_friction_Nspm=base.viscous_friction_Nspm * spread))
    return motors

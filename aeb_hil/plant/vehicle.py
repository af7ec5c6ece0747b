"""Ego vehicle: longitudinal dynamics, load transfer, four wheels, tyres and brakes (pure).

Model (wheels always in FL, FR, RL, RR order):

* body (eq. V1): ``m dv/dt = Σ Fx_i − ½ ρ c_d A v² − c_rr m g``; the rolling resistance is a body
  force that acts only while the vehicle moves and holds it (up to its magnitude) at rest;
* vertical loads with quasi-static load transfer (eq. V2, Gillespie, *Fundamentals of Vehicle
  Dynamics*, SAE 1992, eq. 2-4/2-5)::

      Fz_front = m (g l_r − a h) / L,   Fz_rear = m (g l_f + a h) / L

  split equally left/right, with ``a`` the acceleration of the previous step (negative when
  braking, which loads the front axle);
* wheels (eq. V3): ``I dω/dt = T_drive − T_brake − r Fx`` with ``T_brake`` the brake's friction
  capacity acting against the rotation (a locked wheel stays locked while the brake can hold it);
* tyres: :mod:`plant.tyre` (Burckhardt curve scaled by the road μ);
* brakes and ABS: :mod:`plant.brakes`;
* powertrain: front-wheel drive, ``T_drive = throttle · T_max``, split equally over the front wheels
  (open differential), no gearbox.

Integration. The tyre force is very stiff at low speed (``∂Fx/∂ω ≈ Fz μ c1 c2 r / (f_max v)``, the
wheel eigenvalue ``r² Fz μ′ / (I v)`` exceeds ``2/dt`` below a few m/s), so each step is one
linearised backward-Euler (Rosenbrock-type) step of the coupled body/wheel system (eq. V4)::

    (I_i + dt r ∂Fx_i/∂ω_i) Δω_i = dt (T_i − r Fx_i) − dt r ∂Fx_i/∂v Δv
    m Δv = dt (Σ (Fx_i + ∂Fx_i/∂ω_i Δω_i + ∂Fx_i/∂v Δv) − F_res)

solved in closed form (the Jacobian is arrow-shaped). Only the stabilising part of the slope
(``max(μ′, 0)``) enters the Jacobian; beyond the curve's peak the force is taken explicitly (the
physics is unstable there, and the slope is small). Because the μ-slip curve is concave, the
tangent over-estimates the force when the slip moves far within one step (low speed, torque
jumps); the step is then corrected by Newton iterations (re-linearised at the new point, at most
``_MAX_NEWTON``) until the linearised force matches the curve within 0.2 % of μ·m·g + 1 N. In
steady driving and ABS braking above a few m/s one solve suffices.

A wheel that would turn backwards is clamped at ω = 0 (the brake holds it) and the system is
re-solved with it fixed; a vehicle that would reverse is stopped at v = 0 (friction holds it) and
the wheels are re-solved for that Δv. Hence speed and wheel speeds are never negative and a vehicle
at rest stays at rest. The scheme is dissipative: with the throttle at 0 the kinetic energy of body
and wheels never increases (property-tested).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from aeb_hil.plant import brakes as _brakes
from aeb_hil.plant import tyre as _tyre
from aeb_hil.plant.brakes import BrakeParams, BrakeState
from aeb_hil.plant.tyre import TyreParams
from aeb_hil.units import GRAVITY_MPS2

__all__ = [
    "VehicleInputs",
    "VehicleOutputs",
    "VehicleParams",
    "VehicleState",
    "equilibrium_throttle",
    "initial_state",
    "kinetic_energy_j",
    "resistance_force_n",
    "step",
]

Quad = tuple[float, float, float, float]


@dataclass(frozen=True, slots=True)
class VehicleParams:
    """Ego-vehicle parameters; defaults describe a front-wheel-drive compact car (≈ VW Golf VII).

    Sources of the defaults:

    * ``mass_kg`` 1400: Golf VII 1.4 TSI kerb mass ≈ 1270–1320 kg plus driver and some luggage.
    * ``length_m`` 4.35, ``width_m`` 1.80, ``wheelbase_m`` 2.64: compact-car (C-segment) body,
      Golf VII data sheet (4.26 m × 1.80 m, 2.64 m) rounded into the issue's 4.3–4.5 m range.
    * ``cg_to_front_axle_m`` 1.056 (= 0.4 L): 60 % static load on the front axle, typical of a
      front-engined FWD car; ``cg_height_m`` 0.55: passenger car CG height 0.5–0.6 m (Gillespie
      1992, table 2.1 ranges; Wong, *Theory of Ground Vehicles*, 2008).
    * ``drag_coefficient`` 0.30, ``frontal_area_m2`` 2.20: compact hatchback (Golf VII
      c_d = 0.27–0.30, A = 2.19 m²); ``air_density_kgpm3`` 1.225: ISA sea level.
    * ``rolling_resistance_coefficient`` 0.012: passenger-car radial tyre on asphalt, 0.010–0.015
      (Wong 2008, sec. 1.2; Gillespie 1992, ch. 4).
    * ``wheel_radius_m`` 0.31: dynamic rolling radius of a 205/55 R16 tyre (unloaded 0.316 m).
    * ``wheel_inertia_front_kgm2`` 1.2 (wheel, tyre, disc, half-shaft and differential share) and
      ``wheel_inertia_rear_kgm2`` 0.9: typical values for 16-inch wheels (Kiencke & Nielsen 2005,
      ch. 7, ~1 kg·m²).
    * ``max_drive_torque_nm`` 1500 at the wheels: ≈ 3.5 m/s² on this mass, the average first-gear
      acceleration of a 90–110 kW compact car; no gearbox is modelled (issue requirement 4).
    * ``gravity_mps2`` 9.81.
    """

    mass_kg: float = 1400.0
    length_m: float = 4.35
    width_m: float = 1.80
    wheelbase_m: float = 2.64
    cg_to_front_axle_m: float = 1.056
    cg_height_m: float = 0.55
    drag_coefficient: float = 0.30
    frontal_area_m2: float = 2.20
    air_density_kgpm3: float = 1.225
    rolling_resistance_coefficient: float = 0.012
    wheel_radius_m: float = 0.31
    wheel_inertia_front_kgm2: float = 1.2
    wheel_inertia_rear_kgm2: float = 0.9
    max_drive_torque_nm: float = 1500.0
    gravity_mps2: float = GRAVITY_MPS2
    brakes: BrakeParams = field(default_factory=BrakeParams)
    tyre: TyreParams = field(default_factory=TyreParams)
    # Derived constants for the hot path (not part of the constructor).
    _tyre_a1: float = field(init=False, repr=False, compare=False, default=0.0)
    _tyre_c2: float = field(init=False, repr=False, compare=False, default=0.0)
    _tyre_a3: float = field(init=False, repr=False, compare=False, default=0.0)
    _tyre_a12: float = field(init=False, repr=False, compare=False, default=0.0)

    def __post_init__(self) -> None:
        positive = (
            "mass_kg",
            "length_m",
            "width_m",
            "wheelbase_m",
            "cg_to_front_axle_m",
            "cg_height_m",
            "air_density_kgpm3",
            "wheel_radius_m",
            "wheel_inertia_front_kgm2",
            "wheel_inertia_rear_kgm2",
            "max_drive_torque_nm",
            "gravity_mps2",
        )
        for name in positive:
            value = getattr(self, name)
            if not isinstance(value, int | float) or not math.isfinite(value) or value <= 0.0:
                raise ValueError(f"{name} must be finite and > 0, got {value!r}")
        for name in ("drag_coefficient", "frontal_area_m2", "rolling_resistance_coefficient"):
            value = getattr(self, name)
            if not isinstance(value, int | float) or not math.isfinite(value) or value < 0.0:
                raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
        if self.cg_to_front_axle_m >= self.wheelbase_m:
            raise ValueError(
                f"cg_to_front_axle_m must be < wheelbase_m ({self.wheelbase_m!r}), "
                f"got {self.cg_to_front_axle_m!r}"
            )
        if self.rolling_resistance_coefficient > 0.1:
            raise ValueError(
                "rolling_resistance_coefficient must be <= 0.1, "
                f"got {self.rolling_resistance_coefficient!r}"
            )
        if not isinstance(self.brakes, BrakeParams):
            raise ValueError(f"brakes must be a BrakeParams, got {type(self.brakes).__name__}")
        if not isinstance(self.tyre, TyreParams):
            raise ValueError(f"tyre must be a TyreParams, got {type(self.tyre).__name__}")
        f_max = _tyre.peak_value(self.tyre)
        object.__setattr__(self, "_tyre_a1", self.tyre.c1 / f_max)
        object.__setattr__(self, "_tyre_c2", self.tyre.c2)
        object.__setattr__(self, "_tyre_a3", self.tyre.c3 / f_max)
        object.__setattr__(self, "_tyre_a12", self.tyre.c1 * self.tyre.c2 / f_max)

    @property
    def cg_to_rear_axle_m(self) -> float:
        """``l_r = L − l_f``."""
        return self.wheelbase_m - self.cg_to_front_axle_m


@dataclass(frozen=True, slots=True)
class VehicleState:
    """Vehicle state. ``accel_mps2`` and ``wheel_accel_mps2`` are those of the last step."""

    distance_m: float
    speed_mps: float
    accel_mps2: float
    wheel_omega_radps: Quad
    wheel_accel_mps2: Quad
    brakes: BrakeState


@dataclass(frozen=True, slots=True)
class VehicleInputs:
    """Throttle 0..1, brake pedal 0..1 (``max(driver, ECU)``) and the true road friction μ."""

    throttle: float
    brake_pedal: float
    road_mu: float

    def __post_init__(self) -> None:
        if not 0.0 <= self.throttle <= 1.0:
            raise ValueError(f"throttle must be within [0, 1], got {self.throttle!r}")
        if not 0.0 <= self.brake_pedal <= 1.0:
            raise ValueError(f"brake_pedal must be within [0, 1], got {self.brake_pedal!r}")
        if not 0.0 < self.road_mu <= 1.5:
            raise ValueError(f"road_mu must be within (0, 1.5], got {self.road_mu!r}")


@dataclass(frozen=True, slots=True)
class VehicleOutputs:
    """Everything the plant publishes or judges, after the step (wheels FL, FR, RL, RR).

    ``fx_n`` are the tyre forces used in the step's integration (so ``m·accel = Σ fx − F_res``);
    ``slip`` is evaluated at the new state; ``fz_n`` are the loads used in the step.
    """

    speed_mps: float
    distance_m: float
    accel_mps2: float
    wheel_speed_mps: Quad
    slip: Quad
    fx_n: Quad
    fz_n: Quad
    master_pressure_bar: float
    front_pressure_bar: float
    rear_pressure_bar: float
    wheel_pressure_bar: Quad
    brake_torque_nm: Quad
    drive_torque_nm: Quad
    abs_mode: tuple[int, int, int, int]


def initial_state(speed_mps: float, params: VehicleParams) -> VehicleState:
    """Vehicle at ``speed_mps`` with the wheels rolling freely (ω = v / r) and brakes released."""
    if not math.isfinite(speed_mps) or speed_mps < 0.0:
        raise ValueError(f"speed_mps must be finite and >= 0, got {speed_mps!r}")
    omega = speed_mps / params.wheel_radius_m
    return VehicleState(
        distance_m=0.0,
        speed_mps=speed_mps,
        accel_mps2=0.0,
        wheel_omega_radps=(omega, omega, omega, omega),
        wheel_accel_mps2=(0.0, 0.0, 0.0, 0.0),
        brakes=_brakes.initial_state(params.brakes),
    )


def resistance_force_n(speed_mps: float, params: VehicleParams) -> float:
    """Aerodynamic drag plus rolling resistance for a moving vehicle (eq. V1)."""
    return (
        0.5 * params.air_density_kgpm3 * params.drag_coefficient * params.frontal_area_m2
    ) * speed_mps * speed_mps + params.rolling_resistance_coefficient * params.mass_kg * (
        params.gravity_mps2
    )


def equilibrium_throttle(speed_mps: float, params: VehicleParams) -> float:
    """Throttle that balances drag and rolling resistance at ``speed_mps`` (for the driver)."""
    throttle = (
        resistance_force_n(speed_mps, params) * params.wheel_radius_m / (params.max_drive_torque_nm)
    )
    return min(1.0, max(0.0, throttle))


def static_wheel_loads_n(params: VehicleParams) -> tuple[float, float, float, float]:
    """Vertical wheel loads (FL, FR, RL, RR) of the vehicle at rest on level ground."""
    m, g, length = params.mass_kg, params.gravity_mps2, params.wheelbase_m
    front = 0.5 * m * g * params.cg_to_rear_axle_m / length
    rear = 0.5 * m * g * params.cg_to_front_axle_m / length
    return (front, front, rear, rear)


def decel_per_unit_pedal_mps2(params: VehicleParams) -> float:
    """Deceleration a full brake demand gives where friction allows: all four wheels' brake
    torque at the maximum pressure over the wheel radius and the mass (the pedal map's slope)."""
    b = params.brakes
    return b.torque_gain_nm_per_bar * b.max_pressure_bar / (params.wheel_radius_m * params.mass_kg)


def kinetic_energy_j(state: VehicleState, params: VehicleParams) -> float:
    """Translational plus rotational kinetic energy of the vehicle and its four wheels."""
    w = state.wheel_omega_radps
    return 0.5 * params.mass_kg * state.speed_mps * state.speed_mps + 0.5 * (
        params.wheel_inertia_front_kgm2 * (w[0] * w[0] + w[1] * w[1])
        + params.wheel_inertia_rear_kgm2 * (w[2] * w[2] + w[3] * w[3])
    )


_MAX_NEWTON = 6
_NEWTON_TOL_REL = 2e-3  # of μ·m·g: force mismatch accepted without another Newton iteration
_NEWTON_TOL_ABS_N = 1.0


def _linearise(
    v: float,
    omega: Quad,
    slips: list[float],
    fz_wheel: Quad,
    mu: float,
    r: float,
    v_min: float,
    a1: float,
    c2: float,
    a3: float,
    a12: float,
    g_eff: list[float],
    g_w: list[float],
    g_v: list[float],
) -> None:
    """Tyre forces and their partials ∂Fx/∂ω, ∂Fx/∂v at (v, ω, λ); written into the lists.

    Only the stabilising part of the slope (μ′ > 0) is kept: beyond the peak the force is taken
    explicitly (modified Newton), which keeps ``I + dt r ∂Fx/∂ω`` ≥ I.
    """
    denom = v if v > v_min else v_min
    inv_denom = 1.0 / denom
    moving = v > v_min
    for i in range(4):
        s = slips[i]
        a = s if s >= 0.0 else -s
        e = math.exp(-c2 * a)
        value = a1 * (1.0 - e) - a3 * a
        fz_mu = fz_wheel[i] * mu
        g_eff[i] = -fz_mu * (value if s >= 0.0 else -value)
        slope = a12 * e - a3 if a < 1.0 else 0.0
        if slope > 0.0:
            dfx_dslip = -fz_mu * slope
            g_w[i] = -dfx_dslip * r * inv_denom  # ∂λ/∂ω = −r / max(v, v_min)
            # ∂λ/∂v = r ω / v² above v_min, 1 / v_min below.
            g_v[i] = dfx_dslip * (r * omega[i] * inv_denom * inv_denom if moving else inv_denom)
        else:
            g_w[i] = 0.0
            g_v[i] = 0.0


def _solve(  # noqa: C901 - a 4x4 + 1 closed-form solve with locking: one piece, 1 kHz
    m: float,
    dt_s: float,
    r: float,
    v: float,
    omega: Quad,
    f_res: float,
    t_net: Quad,
    inertia: Quad,
    g_eff: list[float],
    g_w: list[float],
    g_v: list[float],
) -> tuple[float, list[float]]:
    """Closed-form solution of the linearised backward-Euler system (eq. V4).

    Wheel i: ``Δω_i = A_i − B_i Δv`` while free, ``Δω_i = −ω_i`` once its brake holds it at rest;
    body: ``Δv`` from the momentum balance. Wheels that would turn backwards are locked and the
    system re-solved; a body that would reverse is stopped and the wheels re-solved for it.
    """
    coef_a = [0.0, 0.0, 0.0, 0.0]
    coef_b = [0.0, 0.0, 0.0, 0.0]
    sum_g = g_eff[0] + g_eff[1] + g_eff[2] + g_eff[3]
    for i in range(4):
        d_i = inertia[i] + dt_s * r * g_w[i]
        coef_a[i] = dt_s * (t_net[i] - r * g_eff[i]) / d_i
        coef_b[i] = dt_s * r * g_v[i] / d_i
    locked = [False, False, False, False]
    d_omega = [0.0, 0.0, 0.0, 0.0]
    dv = 0.0
    for _ in range(5):
        lhs = m
        rhs = sum_g - f_res
        for i in range(4):
            if locked[i]:
                lhs -= dt_s * g_v[i]
                rhs -= g_w[i] * omega[i]
            else:
                lhs += dt_s * (g_w[i] * coef_b[i] - g_v[i])
                rhs += g_w[i] * coef_a[i]
        dv = dt_s * rhs / lhs
        newly_locked = False
        for i in range(4):
            if locked[i]:
                d_omega[i] = -omega[i]
            else:
                d_omega[i] = coef_a[i] - coef_b[i] * dv
                if omega[i] + d_omega[i] < 0.0:
                    locked[i] = True
                    newly_locked = True
                    d_omega[i] = -omega[i]
        if not newly_locked:
            break
    if v + dv < 0.0:
        # The vehicle stops within the step: friction holds it at rest.
        dv = -v
        for i in range(4):
            if not locked[i]:
                d_omega[i] = coef_a[i] - coef_b[i] * dv
                if omega[i] + d_omega[i] < 0.0:
                    d_omega[i] = -omega[i]
    return dv, d_omega


def _wheel_loads(state: VehicleState, params: VehicleParams) -> Quad:
    """eq. V2: vertical loads with quasi-static load transfer (previous step's acceleration)."""
    m = params.mass_kg
    g = params.gravity_mps2
    length = params.wheelbase_m
    transfer = m * state.accel_mps2 * params.cg_height_m / length
    fz_front = m * g * params.cg_to_rear_axle_m / length - transfer
    fz_total = m * g
    if fz_front < 0.0:
        fz_front = 0.0
    elif fz_front > fz_total:
        fz_front = fz_total
    front, rear = 0.5 * fz_front, 0.5 * (fz_total - fz_front)
    return (front, front, rear, rear)


def _slips(v: float, omega: Quad, r: float, v_min: float) -> list[float]:
    """Longitudinal slips (v - ω r) / max(v, v_min), clipped to [-1, 1]."""
    denom = v if v > v_min else v_min
    inv_denom = 1.0 / denom
    slips = [0.0, 0.0, 0.0, 0.0]
    for i in range(4):
        s = (v - omega[i] * r) * inv_denom
        slips[i] = 1.0 if s > 1.0 else (-1.0 if s < -1.0 else s)
    return slips


@dataclass(frozen=True, slots=True)
class _Step:
    """Increments of one backward-Euler step and the tyre state at its end."""

    dv: float
    d_omega: list[float]
    fx: list[float]
    slip: list[float]


def _integrate(
    state: VehicleState,
    params: VehicleParams,
    mu: float,
    dt_s: float,
    slips: list[float],
    fz_wheel: Quad,
    t_net: Quad,
    f_res: float,
) -> _Step:
    """Linearised backward Euler with Newton corrections (eq. V4).

    The tangent of the concave μ-slip curve over-estimates the force when the slip moves far
    within one step (low speed, pressure or torque jumps): re-linearise at the new point until
    the force matches the curve.
    """
    m = params.mass_kg
    r = params.wheel_radius_m
    v = state.speed_mps
    omega = state.wheel_omega_radps
    v_min = params.tyre.v_min_mps
    a1 = params._tyre_a1
    c2 = params._tyre_c2
    a3 = params._tyre_a3
    a12 = params._tyre_a12
    fz_total = m * params.gravity_mps2
    inertia = (
        params.wheel_inertia_front_kgm2,
        params.wheel_inertia_front_kgm2,
        params.wheel_inertia_rear_kgm2,
        params.wheel_inertia_rear_kgm2,
    )
    # Tyre forces and their partial derivatives at the start of the step (plant.tyre).
    g_eff = [0.0, 0.0, 0.0, 0.0]
    g_w = [0.0, 0.0, 0.0, 0.0]
    g_v = [0.0, 0.0, 0.0, 0.0]
    _linearise(v, omega, slips, fz_wheel, mu, r, v_min, a1, c2, a3, a12, g_eff, g_w, g_v)
    dv, d_omega = _solve(m, dt_s, r, v, omega, f_res, t_net, inertia, g_eff, g_w, g_v)

    fx = [0.0, 0.0, 0.0, 0.0]
    g_true = [0.0, 0.0, 0.0, 0.0]
    slip_new = [0.0, 0.0, 0.0, 0.0]
    for _ in range(_MAX_NEWTON):
        v_new = v + dv
        denom_new = v_new if v_new > v_min else v_min
        worst = 0.0
        for i in range(4):
            w_new = omega[i] + d_omega[i]
            s = (v_new - w_new * r) / denom_new
            s = 1.0 if s > 1.0 else (-1.0 if s < -1.0 else s)
            slip_new[i] = s
            fx[i] = g_eff[i] + g_w[i] * d_omega[i] + g_v[i] * dv
            a = s if s >= 0.0 else -s
            value = a1 * (1.0 - math.exp(-c2 * a)) - a3 * a
            g_true[i] = -fz_wheel[i] * mu * (value if s >= 0.0 else -value)
            err = fx[i] - g_true[i]
            err = err if err >= 0.0 else -err
            if err > worst:
                worst = err
        if worst <= _NEWTON_TOL_REL * mu * fz_total + _NEWTON_TOL_ABS_N:
            break
        omega_it = (
            omega[0] + d_omega[0],
            omega[1] + d_omega[1],
            omega[2] + d_omega[2],
            omega[3] + d_omega[3],
        )
        _linearise(
            v_new, omega_it, slip_new, fz_wheel, mu, r, v_min, a1, c2, a3, a12, g_eff, g_w, g_v
        )
        for i in range(4):
            # Linearisation about the current iterate, expressed in increments from the start.
            g_eff[i] -= g_w[i] * d_omega[i] + g_v[i] * dv
        dv, d_omega = _solve(m, dt_s, r, v, omega, f_res, t_net, inertia, g_eff, g_w, g_v)
    else:
        v_new = v + dv
        denom_new = v_new if v_new > v_min else v_min
        for i in range(4):
            s = (v_new - (omega[i] + d_omega[i]) * r) / denom_new
            slip_new[i] = 1.0 if s > 1.0 else (-1.0 if s < -1.0 else s)
            fx[i] = g_eff[i] + g_w[i] * d_omega[i] + g_v[i] * dv
    return _Step(dv, d_omega, fx, slip_new)


def step(
    state: VehicleState, inputs: VehicleInputs, params: VehicleParams, dt_s: float
) -> tuple[VehicleState, VehicleOutputs]:
    """Advance the vehicle by ``dt_s`` (nominally 1 ms) with linearised backward Euler (eq. V4)."""
    m = params.mass_kg
    g = params.gravity_mps2
    r = params.wheel_radius_m
    v = state.speed_mps
    omega = state.wheel_omega_radps
    fz_wheel = _wheel_loads(state, params)
    # Slip at the start of the step (for the ABS and the linearisation).
    slips = _slips(v, omega, r, params.tyre.v_min_mps)

    brake_state, brake_out = _brakes.step(
        state.brakes,
        _brakes.BrakeInputs(
            pedal=inputs.brake_pedal,
            wheel_slip=(slips[0], slips[1], slips[2], slips[3]),
            wheel_accel_mps2=state.wheel_accel_mps2,
            speed_mps=v,
        ),
        params.brakes,
        dt_s,
    )
    t_brake = brake_out.brake_torque_nm
    t_drive_wheel = 0.5 * inputs.throttle * params.max_drive_torque_nm
    t_net = (
        t_drive_wheel - t_brake[0],
        t_drive_wheel - t_brake[1],
        -t_brake[2],
        -t_brake[3],
    )
    f_res = (
        resistance_force_n(v, params)
        if v > 0.0
        else params.rolling_resistance_coefficient * (m * g)
    )
    inc = _integrate(state, params, inputs.road_mu, dt_s, slips, fz_wheel, t_net, f_res)
    dv, d_omega, fx, slip_new = inc.dv, inc.d_omega, inc.fx, inc.slip

    v_new = v + dv
    if v_new < 0.0:
        v_new = 0.0
    inv_dt = 1.0 / dt_s
    omega_new: Quad = (
        max(0.0, omega[0] + d_omega[0]),
        max(0.0, omega[1] + d_omega[1]),
        max(0.0, omega[2] + d_omega[2]),
        max(0.0, omega[3] + d_omega[3]),
    )
    accel = (v_new - v) * inv_dt
    wheel_accel: Quad = (
        (omega_new[0] - omega[0]) * r * inv_dt,
        (omega_new[1] - omega[1]) * r * inv_dt,
        (omega_new[2] - omega[2]) * r * inv_dt,
        (omega_new[3] - omega[3]) * r * inv_dt,
    )
    distance = state.distance_m + 0.5 * (v + v_new) * dt_s
    new_state = VehicleState(
        distance_m=distance,
        speed_mps=v_new,
        accel_mps2=accel,
        wheel_omega_radps=omega_new,
        wheel_accel_mps2=wheel_accel,
        brakes=brake_state,
    )
    outputs = VehicleOutputs(
        speed_mps=v_new,
        distance_m=distance,
        accel_mps2=accel,
        wheel_speed_mps=(omega_new[0] * r, omega_new[1] * r, omega_new[2] * r, omega_new[3] * r),
        slip=(slip_new[0], slip_new[1], slip_new[2], slip_new[3]),
        fx_n=(fx[0], fx[1], fx[2], fx[3]),
        fz_n=fz_wheel,
        master_pressure_bar=brake_out.master_pressure_bar,
        front_pressure_bar=brake_out.front_pressure_bar,
        rear_pressure_bar=brake_out.rear_pressure_bar,
        wheel_pressure_bar=brake_out.wheel_pressure_bar,
        brake_torque_nm=t_brake,
        drive_torque_nm=(t_drive_wheel, t_drive_wheel, 0.0, 0.0),
        abs_mode=brake_out.abs_mode,
    )
    return new_state, outputs

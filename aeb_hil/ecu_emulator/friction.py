"""Friction estimation in the ECU: Kalman slip estimator, tyre-force estimator, μ identification.

The paper (sec. "Sensor configuration", Pirelli Cyber Tyre) describes the friction-identification
chain as "Kalman Filters (for slip estimation), Dynamic Estimators (for force estimation) and
Pre-defined Reference Curves". This module implements exactly that chain on the signals an ECU
sees on the bus:

1. **Slip** – a two-state Kalman filter (:class:`SpeedBiasKalman`: filterpy's ``KalmanFilter``
   equations, Joseph-form update, written out for the 2x2 case; the tests hold it to filterpy) over
   ``x = [v, b]`` (vehicle speed, accelerometer bias). Process model ``v' = ax_meas - b``,
   ``b' = 0 + w`` (random walk); measurement: a robust wheel-speed reference. While braking the
   wheels run slower than the vehicle, so the reference is the fastest wheel and its noise is
   inflated in proportion to speed (the wheels carry little information about ``v`` then, the
   IMU carries it); a wheel *faster* than the estimate keeps the nominal noise because under
   braking no wheel can be faster than the vehicle. Per-wheel slip
   ``λ_i = (v - ω_i r) / max(v, v_min)``.
2. **Force** – primary: the Cyber Tyre's own ``Fx``/``Fz``. Fallback when it is unavailable: the
   wheel's rotational dynamics ``I ω' = -T_brake - r Fx`` ⇒ ``Fx = (-T_brake - I ω') / r`` with
   ``T_brake = k_axle · p_axle`` and ``ω'`` from the backward difference of the wheel speed.
   That difference is the mean acceleration over the last interval, so torque, load and slip
   are taken at the same interval midpoint (pairing them with the newest sample instead gave
   ±0.1 utilisation errors through ABS cycles). ``Fz`` from the static axle loads plus
   longitudinal load transfer ``m a h / L``.
3. **Identification** – the recent ``(λ, u = -Fx/Fz)`` pairs (utilisation) are fitted by least
   squares on the μ scale of each μ-normalised Burckhardt reference curve
   ``μ_x(λ) = μ · f(λ) / max f``; the best-fitting shape wins.

Identifiability and confidence
------------------------------
μ is the *peak* of the μ-slip curve. Data from the low-slip part of the curve only constrain
the initial slope, and the same slope is produced by many (shape, μ) pairs – e.g. a
dry-asphalt-shaped curve at μ = 0.4 and a snow-shaped one at μ ≈ 0.11 have the same slope at
zero slip. The estimator therefore:

* reports ``known=False, mu=None`` until the window holds ``min_pairs`` samples whose 90th
  percentile slip reaches ``min_slip_excitation`` and whose 90th percentile utilisation reaches
  ``min_utilisation`` – i.e. only after braking has excited the tyres;
* always reports a **lower bound** ``mu_lower_bound = q90(u) - 1.28 σ`` (a one-sided,
  noise-corrected "the road delivered at least this much"); ``mu`` is never below it;
* builds ``confidence`` as the product of
  - *excitation* ``c_e``: how much of the peak has been used, ``e = mu_lower_bound / mu``,
    mapped linearly from ``excitation_low`` (0) to ``excitation_full`` (1). Seeing only the
    linear region gives ``e`` well below 1 and thus low confidence even when the fit looks
    good – that is the physics prior, independent of how many reference shapes we carry;
  - *model agreement* ``c_m = 1 - u_μ / (confidence_rel_tolerance · mu)`` where ``u_μ``
    combines the statistical standard error of the best fit and the spread of μ across the
    reference shapes, weighted by their likelihood ``exp(-ΔSSR / 2σ²)``;
  - *identifiability* ``c_id = 1 - (μ_upper - μ) / (identifiability_tolerance · μ)``: the
    largest μ any reference shape allows when the slips are read ``slip_offset_uncertainty``
    (1 %) too high - the slip is measured against a filtered speed reference that is that
    uncertain under braking. Below the peak this bound is far above the fit (data at 2-5 %
    slip on a 0.85 road allow anything from the 0.41 of a snow shape to over 1.0 of a dry one),
    so the confidence is 0 however well one shape fits; near and past the peak the curves are
    flat and the bound closes on μ (issue 17: before this term the estimator reported 0.41 with
    confidence 0.91 on a 0.85 road). ``mu_upper_bound`` reports the bound;
  - *age* ``c_a = 1 - age / memory_s``: friction is a property of the road patch, so the value
    decays after braking ends and is forgotten after ``memory_s``.

Everything here is deterministic; no clock is read (time comes in the measurement).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np
from numpy.typing import NDArray

from aeb_hil.units import GRAVITY_MPS2

__all__ = [
    "DRY_ASPHALT",
    "ICE",
    "REFERENCE_CURVES",
    "SNOW",
    "WET_ASPHALT",
    "BurckhardtCurve",
    "FrictionEstimate",
    "FrictionEstimator",
    "FrictionEstimatorParams",
    "FrictionMeasurement",
    "SpeedBiasKalman",
    "burckhardt_mu",
]

_Z90 = 1.2816  # one-sided 90 % standard-normal quantile, for the noise-corrected lower bound
FloatArray = NDArray[np.float64]


# --------------------------------------------------------------------------------------------
# Reference curves
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class BurckhardtCurve:
    """Burckhardt μ-slip curve ``f(λ) = c1 (1 - exp(-c2 λ)) - c3 λ`` (Burckhardt 1993).

    Coefficients as tabulated in Kiencke & Nielsen, *Automotive Control Systems*, tab. 7.1.
    Only the *shape* is used: :meth:`normalised` divides by the curve's peak so the reference
    family is ``μ · normalised(λ)`` with peak exactly μ (the plant's convention).
    """

    name: str
    c1: float
    c2: float
    c3: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.c1) and self.c1 > 0.0):
            raise ValueError(f"c1 must be finite and > 0, got {self.c1!r}")
        if not (math.isfinite(self.c2) and self.c2 > 0.0):
            raise ValueError(f"c2 must be finite and > 0, got {self.c2!r}")
        if not (math.isfinite(self.c3) and self.c3 >= 0.0):
            raise ValueError(f"c3 must be finite and >= 0, got {self.c3!r}")
        if self.c1 * self.c2 <= self.c3:
            raise ValueError("c1*c2 must exceed c3 (positive initial slope)")

    @property
    def peak_slip(self) -> float:
        """Slip of the maximum, from ``f'(λ) = c1 c2 exp(-c2 λ) - c3 = 0`` (clipped to 1)."""
        if self.c3 == 0.0:
            return 1.0
        return min(math.log(self.c1 * self.c2 / self.c3) / self.c2, 1.0)

    @property
    def peak_value(self) -> float:
        """``max f`` over λ in [0, 1]."""
        lam = self.peak_slip
        return self.c1 * (1.0 - math.exp(-self.c2 * lam)) - self.c3 * lam

    def normalised(self, slip: FloatArray) -> FloatArray:
        """``f(λ) / max f`` for braking slip in [0, 1] (inputs are clipped to that range)."""
        lam = np.clip(slip, 0.0, 1.0)
        return (self.c1 * (1.0 - np.exp(-self.c2 * lam)) - self.c3 * lam) / self.peak_value


DRY_ASPHALT = BurckhardtCurve("dry_asphalt", 1.2801, 23.99, 0.52)  # the plant's shape
WET_ASPHALT = BurckhardtCurve("wet_asphalt", 0.857, 33.822, 0.347)
SNOW = BurckhardtCurve("snow", 0.1946, 94.129, 0.0646)
ICE = BurckhardtCurve("ice", 0.05, 306.39, 0.0)
REFERENCE_CURVES: tuple[BurckhardtCurve, ...] = (DRY_ASPHALT, WET_ASPHALT, SNOW, ICE)


def burckhardt_mu(slip: float, mu: float, curve: BurckhardtCurve = DRY_ASPHALT) -> float:
    """μ-scaled Burckhardt utilisation ``μ · f(λ)/max f`` for braking slip ``λ >= 0``."""
    return float(mu * curve.normalised(np.asarray(slip, dtype=float)))


# --------------------------------------------------------------------------------------------
# Data types
# --------------------------------------------------------------------------------------------
Quad = tuple[float, float, float, float]


@dataclass(frozen=True, slots=True)
class FrictionMeasurement:
    """One snapshot of the bus signals the estimator needs. Wheel order FL, FR, RL, RR."""

    time_s: float
    wheel_speed_mps: Quad  # ω·r as reported by the ESC
    ax_mps2: float  # IMU longitudinal acceleration, positive forward, biased
    pressure_front_bar: float
    pressure_rear_bar: float
    tyre_fx_n: Quad | None  # Cyber Tyre Fx, positive forward (negative when braking)
    tyre_fz_n: Quad | None  # Cyber Tyre Fz, > 0


@dataclass(frozen=True, slots=True)
class FrictionEstimate:
    """Estimator output. ``mu`` is the potential (peak) friction, ``None`` while unknown."""

    known: bool
    mu: float | None
    confidence: float  # 0..1, see module docstring
    vehicle_speed_mps: float
    accel_bias_mps2: float
    slip: Quad
    # Diagnostics (extra to the brief; all have defaults so positional construction works).
    mu_lower_bound: float | None = None  # the road delivered at least this utilisation
    reference_curve: str | None = None  # name of the best-fitting reference shape
    force_source: str = "none"  # "tyre" (Cyber Tyre), "pressure" (fallback) or "none"
    mu_upper_bound: float | None = None  # the largest μ the data still allow (identifiability)


def _positive(name: str, value: float) -> None:
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"{name} must be finite and > 0, got {value!r}")


def _non_negative(name: str, value: float) -> None:
    if not (math.isfinite(value) and value >= 0.0):
        raise ValueError(f"{name} must be finite and >= 0, got {value!r}")


@dataclass(frozen=True, slots=True)
class FrictionEstimatorParams:
    """Tuning of :class:`FrictionEstimator`. Defaults documented per field.

    Vehicle/brake values are typical C-segment figures; the lead aligns them with the plant.
    """

    # --- Kalman filter: state [v, bias] -------------------------------------------------------
    accel_noise_std_mps2: float = 0.2  # IMU white noise + vibration, typical MEMS ESC sensor
    bias_walk_mps2_per_sqrt_s: float = 0.01  # slow bias/road-grade drift (random walk)
    wheel_speed_noise_std_mps: float = 0.1  # wheel-speed noise + rolling-radius tolerance
    braking_wheel_noise_rel: float = 0.2  # extra σ = 0.2·v on the wheel reference when braking
    # (ABS slips of 10–20 % are normal, so a braked wheel says little about v)
    initial_speed_std_mps: float = 1.0
    initial_bias_std_mps2: float = 0.5  # ≈ 3° of road grade or an uncalibrated sensor
    brake_active_pressure_bar: float = 2.0  # above this the wheels are considered braked
    min_speed_for_slip_mps: float = 1.0  # v_min in λ = (v - ωr)/max(v, v_min)
    max_gap_s: float = 0.5  # a larger time step re-initialises speed (lost frames)
    # --- force estimator (pressure fallback) --------------------------------------------------
    # Vehicle calibration of the ECU: the data of the car it is fitted to (the plant's default
    # compact car, aeb_hil/plant/vehicle.py and aeb_hil/plant/brakes.py), as an ECU supplier
    # would be given them.
    brake_torque_per_bar_front_nm: float = 21.0  # per wheel: 60 Nm/bar total, 70 % front
    brake_torque_per_bar_rear_nm: float = 9.0  # per wheel
    wheel_radius_m: float = 0.31  # 205/55 R16 dynamic rolling radius
    wheel_inertia_kgm2: float = 1.05  # mean of the front (1.2) and rear (0.9) wheel inertia
    vehicle_mass_kg: float = 1400.0
    cg_height_m: float = 0.55
    wheelbase_m: float = 2.64
    front_static_load_fraction: float = 0.6  # front-engined car
    wheel_accel_filter_tau_s: float = 0.0  # optional low-pass on dω/dt; 0 = raw backward
    # difference (noise ≈ 30 N at 0.02 m/s, 100 Hz; any lag distorts ABS cycles far more)
    min_normal_force_n: float = 500.0  # wheels below this load are ignored (Fz ≈ 0 => u blows up)
    # --- identification -----------------------------------------------------------------------
    reference_curves: tuple[BurckhardtCurve, ...] = REFERENCE_CURVES
    min_identification_speed_mps: float = 3.0  # slip is ill-conditioned at low speed
    slip_store_min: float = 0.003  # pairs with less slip carry no μ information
    window_s: float = 1.0  # fit the pairs of the last 1 s of excitation
    memory_s: float = 10.0  # forget μ this long after the last excited sample (≈ 100+ m)
    max_pairs: int = 400  # ring buffer: 1 s × 100 Hz × 4 wheels
    min_pairs: int = 12  # ≥ 3 cycles of 4 wheels before anything is reported
    min_slip_excitation: float = 0.02  # q90 slip needed before μ is "known"
    min_utilisation: float = 0.05  # q90 of |Fx|/Fz needed before μ is "known" (ice ≈ 0.05–0.1)
    utilisation_noise_floor: float = 0.02  # floor on the residual σ of |Fx|/Fz
    excitation_low: float = 0.4  # e = lower bound/μ at which excitation confidence is 0
    excitation_full: float = 0.9  # … and 1 (90 % of the peak has been used)
    confidence_rel_tolerance: float = 0.2  # relative μ uncertainty at which confidence is 0
    slip_offset_uncertainty: float = 0.01  # slip error of the speed reference (module doc)
    identifiability_tolerance: float = 0.5  # (upper bound - μ)/μ at which confidence is 0
    mu_min: float = 0.02  # reported μ is clipped to [mu_min, mu_max]
    mu_max: float = 1.5

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "reference_curves":
                if len(value) == 0 or not all(isinstance(c, BurckhardtCurve) for c in value):
                    raise ValueError("reference_curves must be a non-empty tuple of curves")
            elif f.name in (
                "bias_walk_mps2_per_sqrt_s",
                "braking_wheel_noise_rel",
                "wheel_accel_filter_tau_s",
            ):
                _non_negative(f.name, float(value))
            elif f.name in ("max_pairs", "min_pairs"):
                if not isinstance(value, int) or value < 1:
                    raise ValueError(f"{f.name} must be an int >= 1, got {value!r}")
            else:
                _positive(f.name, float(value))
        if self.min_pairs > self.max_pairs:
            raise ValueError("min_pairs must not exceed max_pairs")
        if not self.front_static_load_fraction < 1.0:
            raise ValueError("front_static_load_fraction must be < 1")
        if not self.excitation_low < self.excitation_full:
            raise ValueError("excitation_low must be < excitation_full")
        if not self.mu_min < self.mu_max:
            raise ValueError("mu_min must be < mu_max")


# --------------------------------------------------------------------------------------------
# Estimator
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class _Fit:
    """Result of one identification (cached between excited samples)."""

    mu: float
    lower_bound: float
    confidence_no_age: float
    curve: str
    upper_bound: float


@dataclass(slots=True)
class _Buffers:
    """Ring buffer of (time, slip, utilisation, reference-curve values) pairs."""

    time_s: FloatArray
    slip: FloatArray
    util: FloatArray
    shapes: FloatArray  # (n_curves, max_pairs): normalised curve value at each stored slip
    write: int = 0
    count: int = 0
    latest_s: float = -math.inf
    fit: _Fit | None = field(default=None)


def _clip1(value: float) -> float:
    return 1.0 if value > 1.0 else (-1.0 if value < -1.0 else value)


def _finite_measurement(m: FrictionMeasurement) -> bool:
    """True when every number is finite (a sum is non-finite iff a term is, or it overflows)."""
    total = m.time_s + m.ax_mps2 + m.pressure_front_bar + m.pressure_rear_bar
    total += math.fsum(m.wheel_speed_mps)
    if m.tyre_fx_n is not None:
        total += math.fsum(m.tyre_fx_n)
    if m.tyre_fz_n is not None:
        total += math.fsum(m.tyre_fz_n)
    return math.isfinite(total)


class SpeedBiasKalman:
    """The slip stage's Kalman filter over ``x = [v, b]`` with ``H = [1, 0]``, in plain floats.

    The equations are filterpy's ``KalmanFilter.predict``/``update`` (``P = F P Fᵀ + Q``; Joseph
    form ``P = (I − K H) P (I − K H)ᵀ + K R Kᵀ``) for ``F = [[1, −dt], [0, 1]]``, ``B = [dt, 0]ᵀ``
    and ``Q = diag(q_v, q_b)``, written out: at 100 Hz the general matrix code cost more than the
    rest of the ECU tick. ``tests/unit/test_friction.py`` runs both side by side.
    """

    __slots__ = ("b", "p00", "p01", "p10", "p11", "v")

    def __init__(self, speed_var: float, bias_var: float) -> None:
        self.v = 0.0
        self.b = 0.0
        self.p00, self.p01, self.p10, self.p11 = speed_var, 0.0, 0.0, bias_var

    def predict(self, dt: float, ax: float, q_v: float, q_b: float) -> None:
        """``v += dt (ax − b)``; ``P = F P Fᵀ + Q``."""
        self.v = self.v - dt * self.b + dt * ax
        p00, p01, p10, p11 = self.p00, self.p01, self.p10, self.p11
        r0_0 = p00 - dt * p10  # row 0 of F P
        r0_1 = p01 - dt * p11
        self.p00 = r0_0 - dt * r0_1 + q_v
        self.p01 = r0_1
        self.p10 = p10 - dt * p11
        self.p11 = p11 + q_b

    def update(self, z: float, r: float) -> None:
        """Measurement ``z`` of ``v`` with variance ``r`` (Joseph form)."""
        p00, p01, p10, p11 = self.p00, self.p01, self.p10, self.p11
        y = z - self.v
        s = p00 + r
        k0 = p00 / s
        k1 = p10 / s
        self.v += k0 * y
        self.b += k1 * y
        a00 = 1.0 - k0  # I − K H = [[a00, 0], [−k1, 1]]
        ap10 = -k1 * p00 + p10  # row 1 of (I − K H) P
        ap11 = -k1 * p01 + p11
        self.p00 = a00 * p00 * a00 + k0 * r * k0
        self.p01 = a00 * p00 * -k1 + a00 * p01 + k0 * r * k1
        self.p10 = ap10 * a00 + k1 * r * k0
        self.p11 = ap10 * -k1 + ap11 + k1 * r * k1


class FrictionEstimator:
    """Stateful wrapper around the three estimation stages."""

    def __init__(self, params: FrictionEstimatorParams = FrictionEstimatorParams()) -> None:
        self.params = params
        p = params
        front, rear = p.brake_torque_per_bar_front_nm, p.brake_torque_per_bar_rear_nm
        self._brake_gain_nm_per_bar: Quad = (front, front, rear, rear)
        curves = p.reference_curves
        # (n_curves, 1) coefficient columns: all reference shapes evaluated in one expression
        self._c1 = np.array([[c.c1] for c in curves])
        self._c2 = np.array([[c.c2] for c in curves])
        self._c3 = np.array([[c.c3] for c in curves])
        self._inv_peak = np.array([[1.0 / c.peak_value] for c in curves])
        self._kf = SpeedBiasKalman(p.initial_speed_std_mps**2, p.initial_bias_std_mps2**2)
        self._buf = _Buffers(
            time_s=np.zeros(p.max_pairs),
            slip=np.zeros(p.max_pairs),
            util=np.zeros(p.max_pairs),
            shapes=np.zeros((len(p.reference_curves), p.max_pairs)),
        )
        self._last_time_s: float | None = None
        self._last_wheels: Quad = (0.0, 0.0, 0.0, 0.0)
        self._wheel_accel_mps2: Quad = (0.0, 0.0, 0.0, 0.0)
        self._last_slip: Quad = (0.0, 0.0, 0.0, 0.0)
        self._last_accel = 0.0
        self._last_pressure: Quad = (0.0, 0.0, 0.0, 0.0)
        self._last: FrictionEstimate = self._unknown(0.0, 0.0, (0.0, 0.0, 0.0, 0.0), "none")
        self.reset()

    # ---------------------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget everything: filter state, force filters and identification window."""
        p = self.params
        self._kf = SpeedBiasKalman(p.initial_speed_std_mps**2, p.initial_bias_std_mps2**2)
        self._last_time_s = None
        self._last_wheels = (0.0, 0.0, 0.0, 0.0)
        self._wheel_accel_mps2 = (0.0, 0.0, 0.0, 0.0)
        self._last_slip = (0.0, 0.0, 0.0, 0.0)
        self._last_accel = 0.0
        self._last_pressure = (0.0, 0.0, 0.0, 0.0)
        self._clear_window()
        self._last = self._unknown(0.0, 0.0, (0.0, 0.0, 0.0, 0.0), "none")

    def _clear_window(self) -> None:
        b = self._buf
        b.write = 0
        b.count = 0
        b.latest_s = -math.inf
        b.fit = None

    @staticmethod
    def _unknown(v: float, bias: float, slip: Quad, source: str) -> FrictionEstimate:
        return FrictionEstimate(False, None, 0.0, v, bias, slip, None, None, source)

    # ---------------------------------------------------------------------------------------
    def update(self, m: FrictionMeasurement) -> FrictionEstimate:
        """Fuse one measurement snapshot; returns the current estimate.

        Measurements with non-finite values or a time stamp not after the previous one are
        ignored (the previous estimate is returned unchanged).
        """
        if not _finite_measurement(m):
            return self._last
        w = m.wheel_speed_mps
        wheels: Quad = (max(w[0], 0.0), max(w[1], 0.0), max(w[2], 0.0), max(w[3], 0.0))
        filtered = self._speed_filter(m, wheels)
        if filtered is None:
            return self._last
        dt, v, bias = filtered
        p = self.params
        # per-wheel braking slip λ = (v - ωr)/max(v, v_min), clipped to [-1, 1]
        inv = 1.0 / max(v, p.min_speed_for_slip_mps)
        slip: Quad = (
            _clip1((v - wheels[0]) * inv),
            _clip1((v - wheels[1]) * inv),
            _clip1((v - wheels[2]) * inv),
            _clip1((v - wheels[3]) * inv),
        )
        pair_slip, util, fz, source = self._utilisation(m, slip, bias)
        est = self._identification(m, dt, v, bias, slip, pair_slip, util, fz, source)
        self._last = est
        return est

    def _speed_filter(
        self, m: FrictionMeasurement, wheels: Quad
    ) -> tuple[float, float, float] | None:
        """1. Kalman filter of vehicle speed and accelerometer bias: (dt, v, bias), or None for
        a measurement not after the previous one."""
        p = self.params
        kf = self._kf
        fastest = max(wheels)
        if self._last_time_s is None or m.time_s - self._last_time_s > p.max_gap_s:
            # (re)initialise speed from the fastest wheel; keep a learnt bias across gaps
            kf.v = fastest
            kf.p00 = p.initial_speed_std_mps**2
            kf.p01 = kf.p10 = 0.0
            self._wheel_accel_mps2 = (0.0, 0.0, 0.0, 0.0)
            dt = 0.0
        else:
            dt = m.time_s - self._last_time_s
            if dt <= 0.0:
                return None
            # process: v_{k+1} = v_k + dt (ax_meas - b), b_{k+1} = b_k  (white accel noise,
            # random-walk bias): F = [[1, -dt], [0, 1]], B = [dt, 0]^T
            kf.predict(
                dt,
                m.ax_mps2,
                (p.accel_noise_std_mps2 * dt) ** 2,
                p.bias_walk_mps2_per_sqrt_s**2 * dt,
            )
            # wheel acceleration for the force fallback: (optionally low-passed) backward
            # difference; with tau = 0 it is the raw difference
            gain = dt / (p.wheel_accel_filter_tau_s + dt)
            last, acc = self._last_wheels, self._wheel_accel_mps2
            self._wheel_accel_mps2 = (
                acc[0] + gain * ((wheels[0] - last[0]) / dt - acc[0]),
                acc[1] + gain * ((wheels[1] - last[1]) / dt - acc[1]),
                acc[2] + gain * ((wheels[2] - last[2]) / dt - acc[2]),
                acc[3] + gain * ((wheels[3] - last[3]) / dt - acc[3]),
            )
        self._last_time_s = m.time_s
        self._last_wheels = wheels

        v_pred = kf.v
        accel_est = m.ax_mps2 - kf.b
        braking = max(m.pressure_front_bar, m.pressure_rear_bar) >= p.brake_active_pressure_bar
        if braking or accel_est < 0.0:
            z = fastest  # braked/dragged wheels run slow: the fastest is closest
        else:
            # traction: driven wheels run fast, use the slower axle (the non-driven one)
            z = 0.5 * min(wheels[0] + wheels[1], wheels[2] + wheels[3])
        r = p.wheel_speed_noise_std_mps**2
        if braking and z < v_pred:
            r += (p.braking_wheel_noise_rel * v_pred) ** 2
        kf.update(z, r)
        if kf.v < 0.0:
            kf.v = 0.0  # no reversing: a braked vehicle stops
        return dt, kf.v, kf.b

    def _utilisation(
        self, m: FrictionMeasurement, slip: Quad, bias: float
    ) -> tuple[Quad, Quad, Quad, str]:
        """2. Force estimator: utilisation u = -Fx/Fz per wheel, paired with its slip.
        Returns (slip, utilisation, Fz, force source)."""
        p = self.params
        accel = m.ax_mps2 - bias
        pf, pr = m.pressure_front_bar, m.pressure_rear_bar
        pressure: Quad = (pf, pf, pr, pr)
        pair_slip = slip
        floor = p.min_normal_force_n
        if m.tyre_fx_n is not None:
            source = "tyre"
            fz = self._normal_force(m, accel)
            fx = m.tyre_fx_n
            util: Quad = (
                -fx[0] / max(fz[0], floor),
                -fx[1] / max(fz[1], floor),
                -fx[2] / max(fz[2], floor),
                -fx[3] / max(fz[3], floor),
            )
        else:
            source = "pressure"
            # The backward difference of ω is the mean wheel acceleration over the last
            # interval, i.e. it belongs to t_{k-1/2}: evaluate torque, load and slip there too
            # (midpoint pairing; pairing it with the values at t_k smears ABS cycles badly).
            last_slip, last_p = self._last_slip, self._last_pressure
            pair_slip = (
                0.5 * (slip[0] + last_slip[0]),
                0.5 * (slip[1] + last_slip[1]),
                0.5 * (slip[2] + last_slip[2]),
                0.5 * (slip[3] + last_slip[3]),
            )
            fz = self._normal_force(m, 0.5 * (accel + self._last_accel))
            rad = p.wheel_radius_m
            inertia = p.wheel_inertia_kgm2
            gain, acc = self._brake_gain_nm_per_bar, self._wheel_accel_mps2
            # wheel dynamics I ω' = -T_brake - r Fx  =>  Fx = (-T_brake - I ω')/r, ω' = a_w/r
            util = tuple(  # type: ignore[assignment]
                -(
                    (-gain[i] * max(0.5 * (pressure[i] + last_p[i]), 0.0) - inertia * acc[i] / rad)
                    / rad
                )
                / max(fz[i], floor)
                for i in range(4)
            )
        self._last_slip = slip
        self._last_accel = accel
        self._last_pressure = pressure
        return pair_slip, util, fz, source

    def _identification(
        self,
        m: FrictionMeasurement,
        dt: float,
        v: float,
        bias: float,
        slip: Quad,
        pair_slip: Quad,
        util: Quad,
        fz: Quad,
        source: str,
    ) -> FrictionEstimate:
        """3. Identification: store the (slip, utilisation) pairs, fit the reference shapes."""
        p = self.params
        b = self._buf
        if dt > 0.0 and v >= p.min_identification_speed_mps:
            sel = [
                i
                for i in range(4)
                if pair_slip[i] >= p.slip_store_min and fz[i] >= p.min_normal_force_n
            ]
            if sel:
                self._store(m.time_s, [pair_slip[i] for i in sel], [util[i] for i in sel])
                b.fit = self._identify()
        if b.count and m.time_s - b.latest_s > p.memory_s:
            self._clear_window()
        fit = b.fit
        if fit is None:
            return self._unknown(v, bias, slip, source)
        age = max(m.time_s - b.latest_s, 0.0)
        c_age = max(0.0, 1.0 - age / p.memory_s)
        return FrictionEstimate(
            True,
            fit.mu,
            min(max(fit.confidence_no_age * c_age, 0.0), 1.0),
            v,
            bias,
            slip,
            fit.lower_bound,
            fit.curve,
            source,
            fit.upper_bound,
        )

    # ---------------------------------------------------------------------------------------
    def _normal_force(self, m: FrictionMeasurement, accel_mps2: float) -> Quad:
        """Per-wheel ``Fz``: the Cyber Tyre's when present, else static load + load transfer."""
        if m.tyre_fz_n is not None:
            return m.tyre_fz_n
        p = self.params
        # static axle loads + longitudinal load transfer m·a·h/L (a < 0 loads the front)
        transfer = p.vehicle_mass_kg * accel_mps2 * p.cg_height_m / p.wheelbase_m
        weight = p.vehicle_mass_kg * GRAVITY_MPS2
        front = 0.5 * (weight * p.front_static_load_fraction - transfer)
        rear = 0.5 * (weight * (1.0 - p.front_static_load_fraction) + transfer)
        return (front, front, rear, rear)

    def _store(self, time_s: float, slip: list[float], util: list[float]) -> None:
        b = self._buf
        cap = self.params.max_pairs
        for s_i, u_i in zip(slip, util, strict=True):
            b.time_s[b.write] = time_s
            b.slip[b.write] = s_i
            b.util[b.write] = u_i
            lam = min(s_i, 1.0)  # slip >= slip_store_min > 0 here
            b.shapes[:, b.write] = (
                self._c1[:, 0] * (1.0 - np.exp(-self._c2[:, 0] * lam)) - self._c3[:, 0] * lam
            ) * self._inv_peak[:, 0]
            b.write = (b.write + 1) % cap
        b.count = min(b.count + len(slip), cap)
        b.latest_s = time_s

    def _identify(self) -> _Fit | None:
        """Least-squares μ per reference shape over the window; best shape + confidence."""
        p = self.params
        b = self._buf
        n_all = b.count
        cap = p.max_pairs
        cutoff = b.latest_s - p.window_s
        oldest = b.write if n_all == cap else 0  # entries are stored in time order
        if b.time_s[oldest] >= cutoff:
            n = n_all
            lam = b.slip[:n_all]
            y = b.util[:n_all]
            g = b.shapes[:, :n_all]
        else:
            n = int(np.count_nonzero(b.time_s[:n_all] >= cutoff))
            idx = (b.write - n + np.arange(n)) % cap  # the n most recent entries
            lam = b.slip[idx]
            y = b.util[idx]
            g = b.shapes[:, idx]
        if n < p.min_pairs:
            return None
        k90 = int(0.9 * (n - 1))
        lam90 = float(np.partition(lam, k90)[k90])
        if lam90 < p.min_slip_excitation:
            return None
        y90 = float(np.partition(y, k90)[k90])
        if y90 < p.min_utilisation:
            return None

        # least squares on the μ scale: min_μ Σ (y - μ g_k)^2  =>  μ_k = Σ g y / Σ g²
        sgy = g @ y
        sgg = (g * g).sum(axis=1)
        syy = float(y @ y)
        mu_k = sgy / sgg
        ssr = np.maximum(syy - mu_k * sgy, 0.0)
        best = int(np.argmin(ssr))
        sigma2 = max(float(ssr[best]) / max(n - 1, 1), p.utilisation_noise_floor**2)
        sigma = math.sqrt(sigma2)

        # likelihood weights of the shapes (Gaussian residuals, common σ) and μ spread
        w = np.exp(-(ssr - ssr[best]) / (2.0 * sigma2))
        w /= w.sum()
        mu_mean = float(w @ mu_k)
        spread = math.sqrt(max(float(w @ (mu_k - mu_mean) ** 2), 0.0))
        stat = sigma / math.sqrt(float(sgg[best]))

        lower = max(y90 - _Z90 * sigma, 0.0)
        mu = min(max(float(mu_k[best]), lower, p.mu_min), p.mu_max)
        lower = min(lower, mu)
        excitation = lower / mu
        c_e = (excitation - p.excitation_low) / (p.excitation_full - p.excitation_low)
        c_m = 1.0 - math.hypot(spread, stat) / (p.confidence_rel_tolerance * mu)
        upper = max(self._upper_bound(lam, y), mu)
        c_id = 1.0 - (upper - mu) / (p.identifiability_tolerance * mu)
        conf = min(max(c_e, 0.0), 1.0) * min(max(c_m, 0.0), 1.0) * min(max(c_id, 0.0), 1.0)
        return _Fit(mu, lower, conf, p.reference_curves[best].name, min(upper, p.mu_max))

    def _upper_bound(self, lam: FloatArray, y: FloatArray) -> float:
        """The largest μ any reference shape gives when the slips are read
        ``slip_offset_uncertainty`` too high (module docstring, identifiability)."""
        shifted = np.clip(lam - self.params.slip_offset_uncertainty, 0.0, 1.0)
        g = (self._c1 * (1.0 - np.exp(-self._c2 * shifted)) - self._c3 * shifted) * self._inv_peak
        sgg = (g * g).sum(axis=1)
        if not np.all(sgg > 0.0):
            return math.inf
        return float(np.max((g @ y) / sgg))

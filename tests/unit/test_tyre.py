"""Unit tests of plant.tyre: Burckhardt curve, normalisation, slip and force conventions."""

from __future__ import annotations

import math

import pytest

from aeb_hil.plant import tyre
from aeb_hil.plant.tyre import TyreParams


def test_dry_asphalt_coefficients_are_burckhardts() -> None:
    assert tyre.BURCKHARDT_DRY_ASPHALT == (1.2801, 23.99, 0.52)


def test_peak_slip_closed_form_and_is_the_maximum() -> None:
    s_star = tyre.peak_slip()
    assert s_star == pytest.approx(math.log(1.2801 * 23.99 / 0.52) / 23.99, rel=1e-12)
    assert s_star == pytest.approx(0.1700, abs=1e-4)
    grid = [i / 10000 for i in range(10001)]
    values = [tyre.burckhardt(s, 1.2801, 23.99, 0.52) for s in grid]
    best = grid[max(range(len(grid)), key=values.__getitem__)]
    assert best == pytest.approx(s_star, abs=1e-4)
    assert tyre.peak_value() == pytest.approx(max(values), rel=1e-7)


def test_normalised_curve_peaks_at_exactly_one() -> None:
    assert tyre.burckhardt_normalised(tyre.peak_slip()) == pytest.approx(1.0, abs=1e-12)
    grid = [i / 2000 for i in range(-2000, 2001)]
    assert max(abs(tyre.burckhardt_normalised(s)) for s in grid) <= 1.0 + 1e-12


@pytest.mark.parametrize("mu", [0.05, 0.2, 0.4, 0.85, 1.0, 1.5])
def test_mu_x_peak_equals_road_mu(mu: float) -> None:
    assert tyre.mu_x(tyre.peak_slip(), mu) == pytest.approx(mu, rel=1e-12)
    assert tyre.mu_x(1.0, mu) < mu
    assert tyre.mu_x(0.05, mu) < mu


@pytest.mark.parametrize(
    ("slip", "expected"),
    [
        (0.0, 0.0),
        (0.05, (1.2801 * (1 - math.exp(-23.99 * 0.05)) - 0.52 * 0.05)),
        (0.5, (1.2801 * (1 - math.exp(-23.99 * 0.5)) - 0.52 * 0.5)),
        (1.0, (1.2801 * (1 - math.exp(-23.99)) - 0.52)),
    ],
)
def test_normalised_values(slip: float, expected: float) -> None:
    assert tyre.burckhardt_normalised(slip) == pytest.approx(expected / tyre.peak_value())


def test_curve_is_odd_and_clipped() -> None:
    for s in (0.01, 0.1, 0.17, 0.6, 1.0):
        assert tyre.burckhardt_normalised(-s) == -tyre.burckhardt_normalised(s)
    assert tyre.burckhardt_normalised(3.0) == tyre.burckhardt_normalised(1.0)
    assert tyre.burckhardt_normalised(-3.0) == tyre.burckhardt_normalised(-1.0)


@pytest.mark.parametrize("slip", [-0.9, -0.3, -0.02, 0.0, 0.02, 0.1, 0.17, 0.3, 0.9])
def test_slope_matches_finite_difference(slip: float) -> None:
    # Central difference; at 0 the odd curve is C1 (slope c1 c2 / f_max from both sides).
    h = 1e-7
    numeric = (tyre.burckhardt_normalised(slip + h) - tyre.burckhardt_normalised(slip - h)) / (
        2 * h
    )
    assert tyre.burckhardt_normalised_slope(slip) == pytest.approx(numeric, rel=1e-5, abs=1e-6)
    assert tyre.burckhardt_normalised_slope(1.5) == 0.0


def test_slope_sign_changes_at_peak() -> None:
    s_star = tyre.peak_slip()
    assert tyre.burckhardt_normalised_slope(s_star) == pytest.approx(0.0, abs=1e-12)
    assert tyre.burckhardt_normalised_slope(s_star - 0.01) > 0.0
    assert tyre.burckhardt_normalised_slope(s_star + 0.01) < 0.0


@pytest.mark.parametrize(
    ("speed", "wheel_speed", "expected"),
    [
        (20.0, 20.0, 0.0),  # free rolling
        (20.0, 16.0, 0.2),  # braking: positive
        (20.0, 0.0, 1.0),  # locked
        (20.0, 24.0, -0.2),  # traction: negative
        (20.0, 100.0, -1.0),  # clipped
        (0.0, 0.0, 0.0),  # standstill: no division by zero
        (0.05, 0.0, 0.25),  # below v_min the denominator is v_min = 0.2 m/s
        (0.0, 0.1, -0.5),  # spinning up from rest
        (1e-12, 0.0, 5e-12),
    ],
)
def test_slip_ratio_table(speed: float, wheel_speed: float, expected: float) -> None:
    assert tyre.slip_ratio(speed, wheel_speed, 0.2) == pytest.approx(expected, abs=1e-15)


def test_force_sign_convention() -> None:
    fx_brake, slip_brake = tyre.longitudinal_force(20.0, 17.0, 4000.0, 0.85)
    assert slip_brake > 0.0
    assert fx_brake < 0.0
    fx_drive, slip_drive = tyre.longitudinal_force(20.0, 21.0, 4000.0, 0.85)
    assert slip_drive < 0.0
    assert fx_drive > 0.0
    fx_peak, _ = tyre.longitudinal_force(20.0, 20.0 * (1 - tyre.peak_slip()), 4000.0, 0.85)
    assert fx_peak == pytest.approx(-0.85 * 4000.0)
    assert tyre.longitudinal_force(0.0, 0.0, 4000.0, 0.85) == (0.0, 0.0)


def test_custom_params_change_the_curve() -> None:
    wet = TyreParams(c1=0.857, c2=33.82, c3=0.347)  # Burckhardt wet asphalt
    assert tyre.peak_slip(wet) == pytest.approx(math.log(0.857 * 33.82 / 0.347) / 33.82)
    assert tyre.burckhardt_normalised(tyre.peak_slip(wet), wet) == pytest.approx(1.0)
    assert tyre.peak_slip(wet) != pytest.approx(tyre.peak_slip())


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("c1", 0.0),
        ("c1", -1.0),
        ("c2", math.nan),
        ("c3", -0.5),
        ("v_min_mps", 0.0),
        ("v_min_mps", math.inf),
    ],
)
def test_params_validation_names_the_field(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=field):
        TyreParams(**{field: value})


def test_params_without_peak_rejected() -> None:
    with pytest.raises(ValueError, match="c1"):
        TyreParams(c1=0.01, c2=1.0, c3=0.5)

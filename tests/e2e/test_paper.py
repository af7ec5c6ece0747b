"""The paper's results, closed loop, with the committed calibration (docs/calibration.md).

* the radar AEB reproduces the paper's result maps: 144/144 open, >= 138/144 obstructed;
* Type A avoids 60/60 km/h in the obstructed field at mu 0.85 and 0.4 and starts braking about
  34 m and 44 m before the conflict point (figures ``fig:GBD2``, ``fig:GBDl2``);
* Type B's request rises exponentially from about 30 % of mu g (figures ``fig:GD1``,
  ``fig:DLKF1``), and at mu 0.4 stops the ego further from the intersection than Type A;
* Type B with an optimistic map (0.6 on a real 0.4) starts braking later but still avoids.

The Type B profile checks run the paper's "friction known a priori" case: the ECU gets the map
mu and no Cyber Tyre estimate (the estimator's early values are the friction in use, not the
potential, see docs/calibration.md); the map case runs the full ECU.
"""

from __future__ import annotations

import dataclasses
import itertools
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

import aeb_hil.ecu_emulator.logic.ecu as ecu_logic
from aeb_hil.ecu_emulator.logic.type_b import TypeBParams
from aeb_hil.hil_runner.scenario import Scenario
from aeb_hil.hil_runner.sim import run
from aeb_hil.hil_runner.sweep import grid_scenarios, sweep

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from tools.paper_maps import PAPER_MAPS, SPEEDS_KPH  # noqa: E402

pytestmark = pytest.mark.slow
G = 9.81


def _run(**kwargs: Any) -> dict[str, Any]:
    base: dict[str, Any] = {"field": "obstructed", "ego_kph": 60.0, "target_kph": 60.0}
    base.update(kwargs)
    return run(Scenario(**base)).record


# --- radar AEB vs the paper's maps --------------------------------------------------------------
def test_radar_reproduces_the_paper_maps() -> None:
    scenarios = grid_scenarios(
        "paper", systems=["radar"], fields=["open", "obstructed"], mus=[0.85]
    )
    records = sweep(scenarios, jobs=2)
    assert not [r for r in records if "error" in r]
    agree = {}
    for field in ("open", "obstructed"):
        paper = PAPER_MAPS[field]
        cells = {
            (r["ego_kph"], r["target_kph"]): r["collision"] for r in records if r["field"] == field
        }
        agree[field] = sum(
            cells[(e, t)] == paper[i][j]
            for i, e in enumerate(SPEEDS_KPH)
            for j, t in enumerate(SPEEDS_KPH)
        )
    assert agree["open"] == 144
    assert agree["obstructed"] >= 138


# --- Type A -------------------------------------------------------------------------------------
@pytest.mark.parametrize(("mu", "paper_m"), [(0.85, 34.0), (0.4, 44.0)])
def test_type_a_avoids_60_60_and_brakes_where_the_paper_does(mu: float, paper_m: float) -> None:
    r = _run(system="type-a", mu=mu)
    assert not r["collision"] and r["aeb_activated"]
    assert r["brake_start_distance_m"] == pytest.approx(paper_m, rel=0.15)
    assert r["stop_distance_m"] is not None and r["stop_distance_m"] > 0.0  # stopped before


def test_type_a_starts_earlier_on_the_wet_road() -> None:
    dry = _run(system="type-a", mu=0.85)["brake_start_distance_m"]
    wet = _run(system="type-a", mu=0.4)["brake_start_distance_m"]
    assert wet > dry + 5.0  # paper: 44 m vs 34 m


# --- Type B -------------------------------------------------------------------------------------
@pytest.fixture
def type_b_requests(monkeypatch: pytest.MonkeyPatch) -> Iterator[list[tuple[float, float]]]:
    """Type B's own request (speed, request) every braking cycle, with the map mu only."""
    rows: list[tuple[float, float]] = []
    step_b, step = ecu_logic.step_type_b, ecu_logic.step

    def recording_step_b(state: Any, inputs: Any, params: Any, dt: float) -> Any:
        new, out = step_b(state, inputs, params, dt)
        if out.decel_request_mps2 > 0.0:
            rows.append((inputs.ego_speed_mps, out.decel_request_mps2))
        return new, out

    def known_friction_step(state: Any, inputs: Any, params: Any, dt: float) -> Any:
        return step(state, dataclasses.replace(inputs, friction_estimate_mu=None), params, dt)

    monkeypatch.setattr(ecu_logic, "step_type_b", recording_step_b)
    monkeypatch.setattr(ecu_logic, "step", known_friction_step)
    yield rows


@pytest.mark.parametrize("mu", [0.85, 0.4])
def test_type_b_request_rises_smoothly_from_30_percent_and_stays_below_85_percent(
    mu: float, type_b_requests: list[tuple[float, float]]
) -> None:
    """Issue 17, done when: first request after >= 1 s, peak <= 0.85 mu g, no step above the
    jerk bound, to standstill (it used to latch to the 10 m/s^2 ceiling with 1-3 m to go)."""
    r = _run(system="type-b", mu=mu)
    assert not r["collision"] and r["aeb_activated"] and r["request_start_s"] >= 1.0
    limit = mu * G
    requests = [q for _, q in type_b_requests]
    assert len(requests) > 100
    bound = TypeBParams().jerk_limit_mps3 * 0.01
    assert max(abs(b - a) for a, b in itertools.pairwise(requests)) <= bound + 1e-9
    start = next(i for i, q in enumerate(requests) if q >= 0.28 * limit)  # after the onset ramp
    assert requests[start] == pytest.approx(0.3 * limit, rel=0.1)  # starts at ~30 % of mu g
    profile = requests[start:]
    assert all(b >= a - 0.02 for a, b in itertools.pairwise(profile))  # rises
    assert profile[-1] > 1.4 * profile[0]
    assert max(requests) <= 0.85 * limit  # toward 80 % of mu g, never the ceiling


def test_type_b_stops_further_from_the_intersection_than_type_a_on_the_wet_road() -> None:
    a = _run(system="type-a", mu=0.4)
    b = _run(system="type-b", mu=0.4)
    assert not a["collision"] and not b["collision"]
    assert b["stop_distance_m"] > a["stop_distance_m"] + 0.5


def test_type_b_with_an_optimistic_map_starts_later_but_still_avoids() -> None:
    right = _run(system="type-b", mu=0.4)
    optimistic = _run(system="type-b", mu=0.4, mu_map=0.6)
    assert not optimistic["collision"] and optimistic["stop_distance_m"] is not None
    assert optimistic["brake_start_distance_m"] < right["brake_start_distance_m"] - 5.0

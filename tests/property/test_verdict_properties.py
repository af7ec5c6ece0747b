"""The verdict's screened rectangle gap gives the exact gap's minimum and contacts (issue 14:
the judge of a run cost 59 ms, nearly all of it distances at samples far from any contact)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from aeb_hil.hil_runner.verdict import rectangle_corners, rectangle_gap, rectangle_gap_screened

finite = st.floats(-30.0, 30.0, allow_nan=False)


@st.composite
def crossing(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray]:
    """Two boxes moving on straight lines (the paper's crossing, any angle), T samples."""
    n = draw(st.integers(1, 300))
    t = np.linspace(0.0, 1.0, n)
    boxes = []
    for _ in range(2):
        x0, y0, vx, vy = draw(finite), draw(finite), draw(finite), draw(finite)
        heading = np.full(n, draw(st.floats(0.0, 2 * np.pi)))
        length, width = draw(st.floats(0.5, 6.0)), draw(st.floats(0.5, 3.0))
        boxes.append(rectangle_corners(x0 + vx * t, y0 + vy * t, heading, length, width))
    return boxes[0], boxes[1]


@settings(max_examples=300, deadline=None, derandomize=True)
@given(crossing())
def test_the_screened_gap_has_the_exact_minimum_and_the_exact_contacts(
    boxes: tuple[np.ndarray, np.ndarray],
) -> None:
    a, b = boxes
    exact = rectangle_gap(a, b)
    screened = rectangle_gap_screened(a, b)
    assert screened.min() == exact.min()
    assert np.array_equal(screened <= 0.0, exact <= 0.0)
    assert np.all(screened <= exact + 1e-9)  # elsewhere a lower bound, never above the gap


def test_a_far_sample_is_a_bound_and_the_closest_is_exact() -> None:
    x = np.array([-50.0, -10.0, 0.0, 10.0])
    zero = np.zeros(4)
    a = rectangle_corners(x, zero, zero, 4.0, 2.0)
    b = rectangle_corners(zero, np.full(4, 5.0), np.full(4, np.pi / 2), 4.0, 2.0)
    exact = rectangle_gap(a, b)
    screened = rectangle_gap_screened(a, b)
    assert screened[2] == exact[2] == 2.0  # 5 m apart, half a length and half a width between
    assert screened[0] < exact[0]

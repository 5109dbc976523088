"""The mission's plane geometry (agents/lines.py), by property."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from agents.mission import lines

metres = st.floats(-100.0, 100.0)
headings = st.floats(0.0, 360.0, exclude_max=True)


def test_right_of_a_northbound_line_is_east() -> None:
    line = (0.0, 0.0, 0.0)
    assert lines.offset_to(line, (5.0, -0.3)) == pytest.approx(0.3)  # line to the right
    assert lines.beside(line, (5.0, 2.0), 0.75) == pytest.approx((5.0, 0.75))
    assert lines.ahead((1.0, 1.0), 90.0, 0.5) == pytest.approx((0.5, 1.0))  # east: right is south
    assert lines.to_body(0.0, 1.0, 90.0) == pytest.approx((1.0, 0.0))


@given(n=metres, e=metres, heading=headings, pn=metres, pe=metres, right=st.floats(-5, 5))
def test_beside_lies_that_far_right_of_the_line(
    n: float, e: float, heading: float, pn: float, pe: float, right: float
) -> None:
    line = (n, e, heading)
    point = lines.beside(line, (pn, pe), right)
    assert -lines.offset_to(line, point) == pytest.approx(right, abs=1e-6)
    # abeam: the same distance along the line as the position
    assert lines.offset_to((*point, heading + 90.0), (pn, pe)) == pytest.approx(0.0, abs=1e-6)


@given(vn=metres, ve=metres, heading=headings, right=st.floats(-5, 5))
def test_body_frame_keeps_the_vector(vn: float, ve: float, heading: float, right: float) -> None:
    forward, r = lines.to_body(vn, ve, heading)
    assert math.hypot(forward, r) == pytest.approx(math.hypot(vn, ve), abs=1e-9)
    assert lines.to_body(*lines.along((0.0, 0.0, heading), forward, r), heading) == pytest.approx(
        (forward, r), abs=1e-9
    )
    assert lines.wrap180(heading + 360.0 * 3) == pytest.approx(lines.wrap180(heading), abs=1e-9)

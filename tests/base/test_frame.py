"""A grid's place in the metric map frame (``jaxplace.base.frame``): headings between
the map frame and the index frame on the four axes and at random angles, the cell of
a point, and cell centres that land back in their cell."""

from __future__ import annotations

import math

import numpy as np
import pytest

from jaxplace.base.frame import MapFrame, cell_of, centre_of, index_of, theta_of_yaw, wrap, yaw_of_theta

FRAME = MapFrame(resolution=0.5, height=4, origin_x=-1.0, origin_y=2.0)


@pytest.mark.parametrize(
    "yaw,step",
    [
        (0.0, (0, 1)),  # +x: along the columns
        (math.pi / 2, (-1, 0)),  # +y: up the page, against the rows
        (math.pi, (0, -1)),  # -x
        (-math.pi / 2, (1, 0)),  # -y: down the rows
    ],
)
def test_the_four_axes(yaw, step):
    theta = theta_of_yaw(yaw)
    np.testing.assert_allclose([math.sin(theta), math.cos(theta)], step, atol=1e-12)
    assert -math.pi <= theta < math.pi


def test_random_headings_point_the_same_way_in_both_frames():
    """A step along yaw ``psi`` in metres moves the point's cell coordinates along the
    index-frame heading ``(sin theta, cos theta)``, and yaw -> theta -> yaw is the
    identity (up to wrapping)."""
    rng = np.random.default_rng(0)
    yaw = rng.uniform(-10, 10, 1000)
    theta = theta_of_yaw(yaw)
    x, y = rng.uniform(-5, 5, (2, 1000))
    r0, c0 = cell_of(FRAME, x, y)
    r1, c1 = cell_of(FRAME, x + np.cos(yaw) * FRAME.resolution, y + np.sin(yaw) * FRAME.resolution)
    np.testing.assert_allclose(r1 - r0, np.sin(theta), atol=1e-9)
    np.testing.assert_allclose(c1 - c0, np.cos(theta), atol=1e-9)
    np.testing.assert_allclose(np.cos(yaw_of_theta(theta) - yaw), 1.0, atol=1e-12)
    assert np.all((wrap(yaw) >= -math.pi) & (wrap(yaw) < math.pi))
    np.testing.assert_allclose(yaw_of_theta(theta), wrap(yaw), atol=1e-9)


def test_the_cell_of_a_point():
    """Rows count from the top: the bottom row is ``height - 1``, its lower-left
    corner at the origin."""
    row, col = cell_of(FRAME, 0.2, 2.3)  # 1.2 m right of and 0.3 m above the origin
    assert (math.floor(row), math.floor(col)) == (3, 2)
    row, col = cell_of(FRAME, -0.9, 3.9)  # near the top-left corner
    assert (math.floor(row), math.floor(col)) == (0, 0)


def test_cell_centres_land_in_their_cells():
    rows, cols = np.meshgrid(np.arange(FRAME.height), np.arange(7), indexing="ij")
    x, y = centre_of(FRAME, rows, cols)
    r, c = cell_of(FRAME, x, y)
    np.testing.assert_allclose(r, rows + 0.5, atol=1e-12)
    np.testing.assert_allclose(c, cols + 0.5, atol=1e-12)
    np.testing.assert_allclose(x[0, 0], FRAME.origin_x + 0.25)
    np.testing.assert_allclose(y[-1, 0], FRAME.origin_y + 0.25)


def test_a_cell_holds_its_lower_and_left_edges():
    f = MapFrame(0.25, 10, -2.0, 3.0)
    for row, col in [(0, 0), (9, 0), (4, 7)]:
        x_left = f.origin_x + col * f.resolution
        y_low = f.origin_y + (f.height - 1 - row) * f.resolution
        assert index_of(f, x_left, y_low) == (row, col)
        assert index_of(f, x_left + 0.2499, y_low + 0.2499) == (row, col)
        assert index_of(f, x_left - 1e-9, y_low) == (row, col - 1)
        assert index_of(f, x_left, y_low - 1e-9) == (row + 1, col)
    rows, cols = index_of(f, np.array([-2.0, -1.9]), np.array([5.4, 5.4]))
    assert rows.tolist() == [0.0, 0.0] and cols.tolist() == [0.0, 0.0]

"""Where a grid lies in a metric map frame, and headings between the two frames.

The planner works on cells ``(row, col)`` and headings in the index frame
(docs/model.md section 1: a heading ``theta`` points along
``(d_row, d_col) = (sin theta, cos theta)``). A robot's map frame (ROS REP 103, the
``map`` frame of Nav2) has ``x`` along the grid's columns, ``y`` up the page
(against the rows, which grow downwards as in an image) and yaw counter-clockwise
from ``x``. ``MapFrame`` places the grid: its lower-left corner, the corner of cell
``(H - 1, 0)``, is at ``(origin_x, origin_y)`` metres (Nav2's ``origin`` with zero
yaw), so cell ``(row, col)`` covers ``x`` in ``[ox + col r, ox + (col + 1) r)`` and
``y`` in ``[oy + (H - 1 - row) r, oy + (H - row) r)``.

A direction ``(dx, dy)`` of yaw ``psi`` is ``(d_row, d_col) = (-dy, dx)``, so the
index-frame heading is ``theta = -psi`` (and back). The functions are plain
arithmetic: they take numpy or JAX arrays (and trace under ``jit``).
"""

from __future__ import annotations

import math
from typing import NamedTuple


class MapFrame(NamedTuple):
    """A grid's place in the metric map frame (module doc)."""

    resolution: float  # metres per cell
    height: int  # H, the grid's rows
    origin_x: float = 0.0  # x of the grid's lower-left corner, m
    origin_y: float = 0.0  # y of the grid's lower-left corner, m


def cell_of(frame: MapFrame, x, y):
    """Fractional ``(row, col)`` of the metric point ``(x, y)``: the cell ``(r, c)``
    holds the points with ``row`` in ``(r, r + 1]`` and ``col`` in ``[c, c + 1)``
    (``index_of``). Floats, of the inputs' kind; may lie off the grid."""
    col = (x - frame.origin_x) / frame.resolution
    row = frame.height - (y - frame.origin_y) / frame.resolution
    return row, col


def index_of(frame: MapFrame, x, y):
    """``(row, col)`` of the cell holding the metric point ``(x, y)`` (module doc: a
    cell holds its lower and left edges, as Nav2's map_server), as whole-valued
    floats of the inputs' kind (cast them to ints); may lie off the grid."""
    row, col = cell_of(frame, x, y)
    return -((-row) // 1) - 1, col // 1


def centre_of(frame: MapFrame, row, col):
    """``(x, y)`` of the centre of cell ``(row, col)``."""
    x = frame.origin_x + (col + 0.5) * frame.resolution
    y = frame.origin_y + (frame.height - 1 - row + 0.5) * frame.resolution
    return x, y


def wrap(angle):
    """An angle in ``[-pi, pi)``."""
    return (angle + math.pi) % (2 * math.pi) - math.pi


def theta_of_yaw(yaw):
    """The index-frame heading of a map-frame yaw (module doc), in ``[-pi, pi)``."""
    return wrap(-yaw)


def yaw_of_theta(theta):
    """The map-frame yaw of an index-frame heading, in ``[-pi, pi)``."""
    return wrap(-theta)


__all__ = ["MapFrame", "cell_of", "centre_of", "index_of", "theta_of_yaw", "wrap", "yaw_of_theta"]

"""How a magnetometer is mounted on the robot.

Robot frame: x forward, y left, z up (ROS REP 103). A mounting is written as where
each of the chip's axes points on the robot, e.g. ``x=forward,y=left,z=up`` (the
default) or ``x=up,z=back`` (the third axis follows from the right-hand rule). It
becomes the rotation matrix ``R`` with ``v_robot = R @ v_chip``: its columns are the
chip's axes expressed in the robot frame.
"""

from __future__ import annotations

import numpy as np

DIRECTIONS = {
    "forward": (1, 0, 0),
    "back": (-1, 0, 0),
    "left": (0, 1, 0),
    "right": (0, -1, 0),
    "up": (0, 0, 1),
    "down": (0, 0, -1),
}
DEFAULT_ORIENTATION = "x=forward,y=left,z=up"
_AXES = ("x", "y", "z")


def parse_orientation(spec: str) -> np.ndarray:
    """``'x=forward,y=left,z=up'`` to the chip-to-robot rotation matrix."""
    given: dict[str, np.ndarray] = {}
    for part in spec.replace(" ", "").lower().split(","):
        if not part:
            continue
        axis, sep, direction = part.partition("=")
        if not sep or axis not in _AXES or direction not in DIRECTIONS:
            raise ValueError(
                f"bad orientation {spec!r}: write e.g. {DEFAULT_ORIENTATION!r}; "
                f"directions are {', '.join(DIRECTIONS)}"
            )
        if axis in given:
            raise ValueError(f"bad orientation {spec!r}: axis {axis} given twice")
        given[axis] = np.array(DIRECTIONS[direction], dtype=float)
    if len(given) < 2:
        raise ValueError(f"bad orientation {spec!r}: give at least two axes")
    if len(given) == 2:
        (a, va), (b, vb) = sorted(given.items())
        missing = next(ax for ax in _AXES if ax not in given)
        # x = y cross z, y = z cross x, z = x cross y
        if (a, b) == ("x", "y"):
            given[missing] = np.cross(va, vb)
        elif (a, b) == ("x", "z"):
            given[missing] = np.cross(vb, va)
        else:
            given[missing] = np.cross(va, vb)
    matrix = np.column_stack([given[ax] for ax in _AXES])
    if not np.allclose(matrix.T @ matrix, np.eye(3)):
        raise ValueError(f"bad orientation {spec!r}: two chip axes point the same way")
    if np.linalg.det(matrix) < 0:
        raise ValueError(f"bad orientation {spec!r}: it is a mirror image, not a rotation")
    return matrix


def orientation_spec(matrix: np.ndarray) -> str:
    """The inverse of ``parse_orientation`` for axis-aligned mountings."""
    names = {v: k for k, v in DIRECTIONS.items()}
    parts = []
    for i, axis in enumerate(_AXES):
        column = tuple(int(round(c)) for c in np.asarray(matrix)[:, i])
        if column not in names:
            raise ValueError("mounting is not axis-aligned")
        parts.append(f"{axis}={names[column]}")
    return ",".join(parts)

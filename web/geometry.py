"""Meshes and rotations for the scene: the four-mecanum-wheel robot to scale, boxes, quaternions.

Frames: world z is up; the robot frame has x forward, y to the left, origin on the floor under
the chassis centre. Meshes are (vertices (V, 3) float32 [m], faces (F, 3) uint32).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# The model's parameters (DESIGN.md, the paper's Table 1).
CHASSIS_LENGTH_M = 0.80  # along robot x
CHASSIS_WIDTH_M = 0.55  # along robot y
WHEEL_RADIUS_M = 0.125  # R_w
HALF_WHEELBASE_M = 0.28  # l_y: wheel centres at x = ±0.28
HALF_TRACK_M = 0.1825  # l_x: wheel centres at y = ±0.1825
WHEEL_WIDTH_M = 0.08
DECK_BOTTOM_M = 0.27  # just above the wheels, so that they show under it
DECK_TOP_M = 0.37
ROLLERS_PER_WHEEL = 10

Mesh = tuple[np.ndarray, np.ndarray]

# Box corners (unit half extents) and their 12 outward-facing triangles.
_BOX_CORNERS = np.array(
    [[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64
)
_BOX_FACES = np.array(
    [
        [0, 1, 3], [0, 3, 2],  # x-
        [4, 6, 7], [4, 7, 5],  # x+
        [0, 4, 5], [0, 5, 1],  # y-
        [2, 3, 7], [2, 7, 6],  # y+
        [0, 2, 6], [0, 6, 4],  # z-
        [1, 5, 7], [1, 7, 3],  # z+
    ],
    dtype=np.uint32,
)  # fmt: skip


def wxyz_from_yaw(yaw: float) -> tuple[float, float, float, float]:
    """Quaternion (w, x, y, z) of a rotation by `yaw` [rad] about world z."""
    return (float(np.cos(yaw / 2)), 0.0, 0.0, float(np.sin(yaw / 2)))


def wxyzs_from_yaws(yaws: np.ndarray) -> np.ndarray:
    """Quaternions (N, 4) of rotations by `yaws` (N,) [rad] about world z."""
    half = 0.5 * np.asarray(yaws, dtype=np.float64)
    out = np.zeros((half.size, 4))
    out[:, 0] = np.cos(half)
    out[:, 3] = np.sin(half)
    return out


def oriented_box(center: np.ndarray, axes: np.ndarray, half_extents: np.ndarray) -> Mesh:
    """A box at `center` (3,) whose local axes are the columns of `axes` (3, 3)."""
    local = _BOX_CORNERS * np.asarray(half_extents, dtype=np.float64)
    vertices = np.asarray(center, dtype=np.float64) + local @ np.asarray(axes).T
    return vertices.astype(np.float32), _BOX_FACES.copy()


def box(center: tuple[float, float, float], size: tuple[float, float, float]) -> Mesh:
    """An axis-aligned box of `size` (x, y, z) [m] at `center` [m]."""
    return oriented_box(np.asarray(center), np.eye(3), 0.5 * np.asarray(size))


def cylinder_y(
    center: tuple[float, float, float], radius: float, width: float, n: int = 24
) -> Mesh:
    """A closed cylinder with its axis along y (a wheel on its axle), `n` sides."""
    a = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    cx, cy, cz = center
    ring = np.stack([cx + radius * np.cos(a), np.zeros(n), cz + radius * np.sin(a)], axis=1)
    left, right = ring.copy(), ring.copy()
    left[:, 1], right[:, 1] = cy + width / 2, cy - width / 2
    hubs = np.array([[cx, cy + width / 2, cz], [cx, cy - width / 2, cz]])
    vertices = np.concatenate([left, right, hubs])
    i = np.arange(n)
    j = (i + 1) % n
    faces = np.concatenate(
        [
            np.stack([i, n + i, n + j], axis=1),  # side
            np.stack([i, n + j, j], axis=1),
            np.stack([np.full(n, 2 * n), j, i], axis=1),  # left cap (+y)
            np.stack([np.full(n, 2 * n + 1), n + i, n + j], axis=1),  # right cap (-y)
        ]
    )
    return vertices.astype(np.float32), faces.astype(np.uint32)


def merge(meshes: list[Mesh]) -> Mesh:
    """One mesh of several: vertices stacked, face indices shifted."""
    vertices, faces, offset = [], [], 0
    for v, f in meshes:
        vertices.append(v)
        faces.append(f + offset)
        offset += len(v)
    return np.concatenate(vertices).astype(np.float32), np.concatenate(faces).astype(np.uint32)


def wheel_centers() -> np.ndarray:
    """Wheel centres (4, 3) in the robot frame: front-left, front-right, rear-left, rear-right."""
    r = WHEEL_RADIUS_M
    return np.array(
        [
            [HALF_WHEELBASE_M, HALF_TRACK_M, r],
            [HALF_WHEELBASE_M, -HALF_TRACK_M, r],
            [-HALF_WHEELBASE_M, HALF_TRACK_M, r],
            [-HALF_WHEELBASE_M, -HALF_TRACK_M, r],
        ]
    )


def _rollers(center: np.ndarray, hand: float) -> list[Mesh]:
    """The rollers of one mecanum wheel, their axes at 45° to the axle (sign `hand`)."""
    meshes = []
    axle = np.array([0.0, 1.0, 0.0])
    for phi in np.linspace(0.0, 2 * np.pi, ROLLERS_PER_WHEEL, endpoint=False):
        radial = np.array([np.cos(phi), 0.0, np.sin(phi)])
        tangent = np.array([-np.sin(phi), 0.0, np.cos(phi)])
        along = (axle + hand * tangent) / np.sqrt(2.0)
        across = np.cross(radial, along)
        axes = np.stack([along, radial, across], axis=1)
        c = center + radial * (WHEEL_RADIUS_M - 0.012)
        meshes.append(oriented_box(c, axes, np.array([0.055, 0.012, 0.014])))
    return meshes


@dataclass(frozen=True, slots=True)
class RobotMeshes:
    """The robot in three parts so each takes its own colour: body (status), wheels, details."""

    body: Mesh
    wheels: Mesh
    details: Mesh


def robot_meshes() -> RobotMeshes:
    """The 4-MWMMR to scale: chassis 0.80 × 0.55 m over four mecanum wheels of radius 0.125 m
    at (±l_y, ±l_x) = (±0.28, ±0.1825) m, a load on top, an arrow marking the front."""
    deck_h = DECK_TOP_M - DECK_BOTTOM_M
    deck = box((0.0, 0.0, DECK_BOTTOM_M + deck_h / 2), (CHASSIS_LENGTH_M, CHASSIS_WIDTH_M, deck_h))
    load = box((-0.05, 0.0, DECK_TOP_M + 0.09), (0.42, 0.36, 0.18))  # a FOUP carrier
    body = merge([deck, load])

    centers = wheel_centers()
    hubs = [cylinder_y(tuple(c), WHEEL_RADIUS_M - 0.024, WHEEL_WIDTH_M) for c in centers]
    axles = [box((c[0], c[1], c[2]), (0.05, 0.10, 0.05)) for c in centers]
    wheels = merge(hubs + axles)

    rollers: list[Mesh] = []
    for c in centers:
        # X configuration: front-left and rear-right rollers lean one way, the others the other.
        hand = 1.0 if (c[0] > 0) == (c[1] > 0) else -1.0
        rollers.extend(_rollers(c, hand))
    z = DECK_TOP_M + 0.002
    arrow = (
        np.array(
            [
                [0.38, 0.0, z], [0.24, 0.12, z], [0.24, -0.12, z],
                [0.38, 0.0, z - 0.01], [0.24, 0.12, z - 0.01], [0.24, -0.12, z - 0.01],
            ],
            dtype=np.float32,
        ),
        np.array([[0, 1, 2], [3, 5, 4], [0, 3, 4], [0, 4, 1],
                  [1, 4, 5], [1, 5, 2], [2, 5, 3], [2, 3, 0]], dtype=np.uint32),
    )  # fmt: skip
    details = merge([*rollers, arrow])
    return RobotMeshes(body=body, wheels=wheels, details=details)


def safe_name(s: str) -> str:
    """`s` as one segment of a scene node path: letters, digits, `-` and `_` only."""
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in s)

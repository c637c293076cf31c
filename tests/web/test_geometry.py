"""The robot's meshes and the rotations of the scene: pure numpy, checked without a browser."""

from __future__ import annotations

import numpy as np

from web import geometry


def test_robot_is_to_scale() -> None:
    m = geometry.robot_meshes()
    body = m.body[0]
    # Chassis 0.80 x 0.55 m.
    assert np.isclose(body[:, 0].max() - body[:, 0].min(), geometry.CHASSIS_LENGTH_M)
    assert np.isclose(body[:, 1].max() - body[:, 1].min(), geometry.CHASSIS_WIDTH_M)
    # Four wheels of radius 0.125 m at (±0.28, ±0.1825) m, touching the floor.
    centers = geometry.wheel_centers()
    assert sorted(map(tuple, np.round(centers[:, :2], 4).tolist())) == sorted(
        [(0.28, 0.1825), (0.28, -0.1825), (-0.28, 0.1825), (-0.28, -0.1825)]
    )
    rollers = m.details[0]
    assert np.isclose(rollers[:, 2].min(), 0.0, atol=0.01)  # the rollers meet the floor
    assert rollers[:, 2].max() <= geometry.DECK_TOP_M + 0.01
    for v, f in (m.body, m.wheels, m.details):
        assert v.dtype == np.float32 and f.dtype == np.uint32
        assert f.max() < len(v)


def test_quaternions_from_yaw() -> None:
    yaws = np.array([0.0, np.pi / 2, -np.pi])
    q = geometry.wxyzs_from_yaws(yaws)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0)
    np.testing.assert_allclose(q[1], geometry.wxyz_from_yaw(np.pi / 2))
    np.testing.assert_allclose(q[0], (1, 0, 0, 0))


def test_box_faces_point_outwards() -> None:
    v, f = geometry.box((0.0, 0.0, 0.0), (2.0, 1.0, 1.0))
    tri = v[f].astype(np.float64)
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    centroids = tri.mean(axis=1)
    assert np.all(np.einsum("ij,ij->i", normals, centroids) > 0)

import numpy as np

from hinflow.tracking.geometry import backproject, invert, project, transform


def _random_camera(rng):
    K = np.array([[64.0, 0, 64], [0, 64, 64], [0, 0, 1]]) * rng.uniform(0.8, 1.2)
    K[2, 2] = 1
    a = rng.normal(size=3)
    A = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    R = np.linalg.qr(np.eye(3) + 0.3 * A)[0]
    if np.linalg.det(R) < 0:
        R[:, 0] *= -1
    return K, np.concatenate([R, rng.normal(size=(3, 1))], 1)


def test_project_backproject_round_trip_subpixel():
    rng = np.random.default_rng(0)
    for _ in range(20):
        K, E = _random_camera(rng)
        uv = rng.uniform(0, 128, (1, 50, 2))
        z = rng.uniform(0.1, 3.0, (1, 50))
        world = backproject(uv, z, K[None], E[None])
        uv2, z2 = project(world, K[None], E[None])
        assert np.abs(uv2 - uv).max() < 0.5 and np.abs(uv2 - uv).max() < 1e-6
        np.testing.assert_allclose(z2, z, atol=1e-9)


def test_invert_and_transform():
    rng = np.random.default_rng(1)
    _, E = _random_camera(rng)
    T = np.eye(4)
    T[:3] = E
    p = rng.normal(size=(10, 3))
    np.testing.assert_allclose(transform(invert(T)[None], transform(T[None], p)), p, atol=1e-9)

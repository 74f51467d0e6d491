"""graspd_jax.rotations against scipy.spatial.transform.Rotation, round trips, gradients."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from graspd_jax import rotations as rot

TOL = 1e-5  # float32 rotation entries


@pytest.fixture(scope="module")
def quats() -> np.ndarray:
    """(N, 4) random unit quaternions wxyz, plus identity and half-turns (w = 0)."""
    q = Rotation.random(64, random_state=0).as_quat(scalar_first=True)
    special = np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1], [0, 1, 1, 0]])
    special = special / np.linalg.norm(special, axis=1, keepdims=True)
    return np.concatenate([q, special]).astype(np.float32)


def _canon(q: np.ndarray) -> np.ndarray:
    """Quaternion sign fixed by its first non-zero component being positive."""
    q = np.asarray(q, np.float64)
    lead = np.take_along_axis(q, np.argmax(np.abs(q) > 1e-6, axis=-1)[..., None], axis=-1)
    return q * np.sign(lead)


def test_quat_to_mat_matches_scipy(quats):
    got = jax.vmap(rot.quat_to_mat)(jnp.asarray(quats))
    want = Rotation.from_quat(quats, scalar_first=True).as_matrix()
    np.testing.assert_allclose(got, want, atol=TOL)


def test_quat_to_mat_normalises():
    q = np.array([2.0, -1.0, 0.5, 3.0], np.float32)
    want = Rotation.from_quat(q / np.linalg.norm(q), scalar_first=True).as_matrix()
    np.testing.assert_allclose(rot.quat_to_mat(jnp.asarray(q)), want, atol=TOL)


def test_mat_to_quat_round_trip(quats):
    mats = Rotation.from_quat(quats, scalar_first=True).as_matrix().astype(np.float32)
    got = np.asarray(jax.vmap(rot.mat_to_quat)(jnp.asarray(mats)))
    assert np.all(got[:, 0] >= 0)
    np.testing.assert_allclose(np.linalg.norm(got, axis=1), 1.0, atol=TOL)
    np.testing.assert_allclose(_canon(got), _canon(quats), atol=1e-4)


def test_rot6d_round_trip(quats):
    mats = Rotation.from_quat(quats, scalar_first=True).as_matrix().astype(np.float32)
    r6 = jax.vmap(rot.mat_to_rot6d)(jnp.asarray(mats))
    np.testing.assert_allclose(r6[:, :3], mats[:, :, 0], atol=0)
    np.testing.assert_allclose(r6[:, 3:], mats[:, :, 1], atol=0)
    np.testing.assert_allclose(jax.vmap(rot.rot6d_to_mat)(r6), mats, atol=TOL)


def test_rot6d_to_mat_orthonormalises_gram_schmidt():
    r6 = np.random.default_rng(1).normal(size=(32, 6))
    got = np.asarray(jax.vmap(rot.rot6d_to_mat)(jnp.asarray(r6, jnp.float32)), np.float64)
    np.testing.assert_allclose(got @ got.transpose(0, 2, 1), np.broadcast_to(np.eye(3), got.shape),
                               atol=TOL)
    np.testing.assert_allclose(np.linalg.det(got), 1.0, atol=TOL)
    a1 = r6[:, :3] / np.linalg.norm(r6[:, :3], axis=1, keepdims=True)
    np.testing.assert_allclose(got[:, :, 0], a1, atol=TOL)
    # second column lies in the span of a1, a2 on a2's side
    assert np.all(np.einsum("ni,ni->n", got[:, :, 1], r6[:, 3:]) > 0)


def test_random_quat_unit_and_uniform():
    q = np.asarray(rot.random_quat(jax.random.key(0), (4096,)))
    assert q.shape == (4096, 4)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=TOL)
    assert np.all(q[:, 0] >= 0)
    # Haar measure: E[R] = 0 (each entry's mean is 0, std of the mean ~ 1/sqrt(3 * 4096)).
    mean_r = Rotation.from_quat(q, scalar_first=True).as_matrix().mean(axis=0)
    assert np.abs(mean_r).max() < 0.05
    assert rot.random_quat(jax.random.key(1)).shape == (4,)


@pytest.mark.parametrize(
    "fn, x",
    [
        (rot.quat_to_mat, np.zeros(4)),
        (rot.quat_to_mat, np.array([1.0, 0, 0, 0])),
        (rot.rot6d_to_mat, np.zeros(6)),
        (rot.rot6d_to_mat, np.array([1.0, 0, 0, 2.0, 0, 0])),  # parallel columns
        (rot.mat_to_quat, np.eye(3)),
        (rot.mat_to_quat, np.diag([1.0, -1.0, -1.0])),  # half-turn, trace -1
        (rot.mat_to_quat, np.zeros((3, 3))),
    ],
)
def test_gradients_finite_at_singular_points(fn, x):
    jac = jax.jit(jax.jacobian(fn))(jnp.asarray(x, jnp.float32))
    assert np.all(np.isfinite(np.asarray(jac)))


def test_gradients_match_finite_differences_float64():
    with jax.enable_x64(True):
        q = jnp.asarray([0.3, -0.5, 0.7, 0.2], jnp.float64)
        r6 = jnp.asarray([0.9, 0.1, -0.3, 0.2, 1.1, 0.4], jnp.float64)
        m = rot.quat_to_mat(q)
        eps = np.sqrt(np.finfo(np.float64).eps)
        for fn, x in [(rot.quat_to_mat, q), (rot.rot6d_to_mat, r6), (rot.mat_to_quat, m)]:
            jac = np.asarray(jax.jit(jax.jacobian(fn))(x)).reshape(-1, x.size)
            steps = eps * np.eye(x.size).reshape(x.size, *x.shape)
            f = jax.jit(jax.vmap(fn))
            fd = (np.asarray(f(x + steps)) - np.asarray(f(x - steps))).reshape(x.size, -1) / (
                2 * eps
            )
            np.testing.assert_allclose(jac, fd.T, atol=1e-6)

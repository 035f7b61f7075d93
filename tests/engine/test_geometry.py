"""engine.geometry.umeyama: the one least-squares similarity of point sets."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from keypose.engine.geometry import umeyama


@pytest.mark.parametrize("dim", [2, 3])
def test_a_known_similarity_is_recovered(dim):
    rng = np.random.default_rng(dim)
    src = rng.normal(size=(40, dim))
    R = Rotation.random(random_state=1).as_matrix() if dim == 3 else np.array([[0.6, -0.8], [0.8, 0.6]])
    t = rng.normal(size=dim)
    s, R_fit, t_fit = umeyama(src, 2.5 * src @ R.T + t)
    assert s == pytest.approx(2.5, rel=1e-12)
    np.testing.assert_allclose(R_fit, R, atol=1e-12)
    np.testing.assert_allclose(t_fit, t, atol=1e-12)


def test_a_mirror_image_is_not_fitted_by_a_reflection():
    rng = np.random.default_rng(0)
    src = rng.normal(size=(30, 3))
    _, R, _ = umeyama(src, src * [1, 1, -1])
    assert np.linalg.det(R) == pytest.approx(1.0)

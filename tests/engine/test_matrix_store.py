"""What the analysis stores of its N x N matrices, and the sizes the free-space check asks for."""
import numpy as np

from keypose.engine import matrix_store as ms
from keypose.engine.distance import smooth
from keypose.engine.edgels import EdgelSet, Edgels, body_transform


def test_sizes_known_in_advance():
    # C of both parts, float32; the scratch sums: count uint16 + sums float32, both parts.
    assert ms.features_bytes(1000, scratch_on_disk=False) == 2 * 4 * 1000 ** 2
    assert ms.features_bytes(1000, scratch_on_disk=True) == (2 * 4 + 2 * (2 + 4)) * 1000 ** 2
    assert ms.scratch_in_memory(1000, available=2 * 12 * 1000 ** 2)
    assert not ms.scratch_in_memory(1000, available=2 * 12 * 1000 ** 2 - 1)


def test_scratch_holds_counts_exactly():
    e = Edgels(np.zeros((5, 2), np.float32), np.ones((5, 2), np.float32), np.zeros(5, np.int8),
               np.zeros(5, np.int8), body_transform(np.array([0.0, 0.0]), np.array([[0.0, 1.0], [0.0, 1.0]])))
    count, total = ms.scratch_arrays(3, EdgelSet.pack([e, e, None]))
    assert count.dtype == np.uint16 and total.dtype == np.float32 and count.shape == (2, 3, 3)


def test_d_is_computed_from_c_and_beta_when_asked():
    rng = np.random.default_rng(0)
    X = rng.random((40, 3))
    C = np.linalg.norm(X[:, None] - X[None], axis=-1).astype(np.float32)
    m = ms.Matrices(C=C, beta=0.3)
    assert "D" not in m and set(m) == {"C"}
    D = m["D"]
    assert D.tobytes() == smooth(C, 0.3).tobytes()      # the selection's own D, bit for bit
    assert m["D"] is D                                   # computed once

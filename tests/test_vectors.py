"""The committed C reference vectors are exactly what the Python reference produces now."""

from pathlib import Path

import numpy as np
import pytest

from flexbeam import testvectors

VECTORS = Path(__file__).resolve().parents[1] / "runtime" / "tests" / "vectors"


@pytest.mark.parametrize("name,make", [("saturate.bin", testvectors.saturate_vectors),
                                       ("propagate.bin", testvectors.propagate_vectors)])
def test_committed_vectors_are_fresh(name, make):
    committed = np.fromfile(VECTORS / name, dtype="<f8")
    fresh = np.asarray(make(), dtype="<f8")
    assert committed.shape == fresh.shape, f"regenerate with `make vectors` ({name})"
    # the files hold exact doubles; a fresh run may differ in the last bits where a newer
    # scipy/BLAS rounds expm or a matrix product differently, never more
    np.testing.assert_allclose(committed, fresh, rtol=1e-12, atol=0,
                               err_msg=f"regenerate with `make vectors` ({name})")

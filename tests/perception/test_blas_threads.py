"""Perception's BLAS thread limit: set inside the block, restored after it, also on errors."""

import numpy as np
import pytest

from imengine_core.blas import _openblas_thread_controls, blas_threads


def test_blas_threads_limits_and_restores():
    controls = _openblas_thread_controls()
    assert controls, "numpy's bundled OpenBLAS was not found"
    before = [get() for get, _ in controls]
    with blas_threads(1):
        assert [get() for get, _ in controls] == [1] * len(controls)
        a = np.random.default_rng(0).random((50, 50))
        assert np.allclose(np.linalg.solve(a, a @ np.ones(50)), 1.0)
    assert [get() for get, _ in controls] == before
    with pytest.raises(RuntimeError):
        with blas_threads(1):
            raise RuntimeError("inside")
    assert [get() for get, _ in controls] == before

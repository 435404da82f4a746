"""Limit the OpenBLAS threads of numpy and scipy for a block of code."""

from __future__ import annotations

import ctypes
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from functools import lru_cache
from pathlib import Path

import numpy as np


@lru_cache(maxsize=1)
def _openblas_thread_controls() -> tuple[tuple[Callable[[], int], Callable[[int], None]], ...]:
    """``(get, set)`` thread-count functions of the OpenBLAS builds that numpy and scipy bundle."""
    import scipy

    out = []
    for pkg, suffix in ((np, "64_"), (scipy, "")):
        assert pkg.__file__ is not None  # numpy and scipy are regular packages, loaded from files
        for path in sorted((Path(pkg.__file__).parent.parent / f"{pkg.__name__}.libs").glob("libscipy_openblas*.so*")):
            lib = ctypes.CDLL(str(path))  # the loaded library itself (dlopen of a loaded path)
            get = getattr(lib, f"scipy_openblas_get_num_threads{suffix}", None)
            set_ = getattr(lib, f"scipy_openblas_set_num_threads{suffix}", None)
            if get is not None and set_ is not None:
                get.restype, set_.argtypes = ctypes.c_int, [ctypes.c_int]
                out.append((get, set_))
    return tuple(out)


@contextmanager
def blas_threads(n: int) -> Iterator[None]:
    """Runs the block with numpy's and scipy's OpenBLAS limited to ``n`` threads, then restores them.

    Perception's linear algebra works on small matrices (3x3 SVDs, a 36-unknown depth field):
    on a loaded machine OpenBLAS's threads cost more in hand-offs than they save. Where the
    OpenBLAS builds are not found (another BLAS), nothing changes.
    """
    controls = _openblas_thread_controls()
    before = [get() for get, _ in controls]
    try:
        for _, set_ in controls:
            set_(int(n))
        yield
    finally:
        for (_, set_), k in zip(controls, before, strict=True):
            set_(k)

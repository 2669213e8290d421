"""A BLAS thread limit for the identification's many small dense factorisations.

The regressor blocks (hundreds to thousands of rows, tens of columns) are far too small for a
multithreaded BLAS: on a loaded 2-core machine OpenBLAS's threads spin against each other and
a 700×70 QR took 60 ms instead of 4, a 300×156 SVD 3 s instead of 13 ms (measured here).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

from threadpoolctl import threadpool_limits


@contextmanager
def single_threaded_blas() -> Iterator[None]:
    """Run the block with the BLAS libraries on one thread; restore them afterwards."""
    with threadpool_limits(limits=1, user_api="blas"):
        yield

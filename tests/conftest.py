"""Everything steps 2x2 to 8x8 matrices thousands of times: OpenBLAS's worker threads only
compete for the cores (expm of an 8x8 takes ~5 ms with them on a loaded 2-core machine,
~0.02 ms without), so the tests run single-threaded BLAS, as every `gpibot` command does."""

import pytest
from threadpoolctl import threadpool_limits


@pytest.fixture(autouse=True, scope="session")
def _single_threaded_blas():
    with threadpool_limits(limits=1):
        yield

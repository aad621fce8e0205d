"""``limit_blas_threads`` reaches the BLAS libraries loaded after it, and leaves a user's choice alone."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from negfb_control.threads import BLAS_THREAD_VARIABLES

#: run in a fresh interpreter: the limit first, then the libraries the planners and the
#: mixtures use (scipy's OpenBLAS loads with scipy.linalg, after any entry point's call)
_PROBE = """
import json
from negfb_control.threads import limit_blas_threads
limit_blas_threads()
import numpy, scipy.linalg, sklearn.mixture
from threadpoolctl import threadpool_info
print(json.dumps([[i["internal_api"], i["num_threads"]] for i in threadpool_info()]))
"""


def _threads(**env: str) -> list[tuple[str, int]]:
    clean = {k: v for k, v in os.environ.items() if k not in BLAS_THREAD_VARIABLES}
    out = subprocess.run(
        [sys.executable, "-c", _PROBE],
        env={**clean, **env},
        capture_output=True,
        text=True,
        check=True,
        timeout=120,
    ).stdout
    return [tuple(pool) for pool in json.loads(out)]


def test_libraries_loaded_after_the_limit_run_one_thread():
    pools = _threads()
    assert any(api == "openblas" for api, _ in pools)  # scipy's, loaded after the call
    assert all(n == 1 for _, n in pools), pools


@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="one CPU: OpenBLAS runs one thread anyway")
def test_a_thread_count_the_user_exported_is_kept():
    pools = _threads(OPENBLAS_NUM_THREADS="2")
    assert [n for api, n in pools if api == "openblas"] and all(
        n == 2 for api, n in pools if api == "openblas"
    ), pools

"""One thread per process for every numeric library: processes are lanebus's unit of parallelism.

:func:`set_single_thread` needs no torch: a role that never computes with torch (the recorder, the
coordinator's tools) does not pay for importing it. Torch, when a process has it or imports it later
(through :mod:`lanebus.common.networks`), gets one intra-op and one inter-op thread.

    >>> set_single_thread(); import os; os.environ["OMP_NUM_THREADS"]
    '1'
"""

from __future__ import annotations

import os
import sys

from threadpoolctl import threadpool_limits

__all__ = ["set_single_thread", "single_thread_requested", "limit_torch"]

_requested = False


def set_single_thread() -> None:
    """One BLAS thread for numpy now, and one thread for torch now or whenever it is imported."""
    global _requested
    _requested = True
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = "1"  # libraries loaded after this, in this process and its children
    threadpool_limits(1)  # OpenBLAS would otherwise split a product of the hand-written gradient over every core
    if "torch" in sys.modules:
        limit_torch()


def single_thread_requested() -> bool:
    return _requested


def limit_torch() -> None:
    import torch

    torch.set_num_threads(1)
    try:
        torch.set_num_interop_threads(1)
    except RuntimeError:  # already set once in this process, or parallel work has run
        pass

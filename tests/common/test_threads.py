"""One thread per process: torch gets one intra-op and one inter-op thread whether it came in before or after the
role asked, numpy's BLAS one; and the recorder, which never computes with torch, does not import it."""

import subprocess
import sys

import pytest

_BEFORE = """
import torch, lanebus.common.networks
from lanebus.common.threads import set_single_thread
set_single_thread()
"""
_AFTER = """
from lanebus.common.threads import set_single_thread
set_single_thread()
import torch, lanebus.common.networks
"""
_CHECK = """
from threadpoolctl import threadpool_info
assert (torch.get_num_threads(), torch.get_num_interop_threads()) == (1, 1), (torch.get_num_threads(), torch.get_num_interop_threads())
assert all(lib["num_threads"] == 1 for lib in threadpool_info()), threadpool_info()
"""


@pytest.mark.parametrize("order", [_BEFORE, _AFTER], ids=["torch first", "torch after"])
def test_torch_and_blas_get_one_thread_whichever_comes_first(order):
    res = subprocess.run([sys.executable, "-c", order + _CHECK], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]


def test_the_recorder_does_not_import_torch():
    code = "import sys, lanebus.deploy.archive.recorder; assert 'torch' not in sys.modules, 'torch imported'"
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]

"""The checked-in lanebus_pb2.py is exactly what protoc makes of lanebus.proto."""

import shutil
from pathlib import Path

import pytest

from lanebus.common import bus

grpc_tools = pytest.importorskip("grpc_tools.protoc")


def test_generated_code_matches_the_proto(tmp_path):
    src = Path(bus.__file__).parent
    shutil.copy(src / "lanebus.proto", tmp_path / "lanebus.proto")
    assert grpc_tools.main(["protoc", f"-I{tmp_path}", f"--python_out={tmp_path}", str(tmp_path / "lanebus.proto")]) == 0
    assert (tmp_path / "lanebus_pb2.py").read_text() == (src / "lanebus_pb2.py").read_text(), \
        "common/bus/lanebus_pb2.py is stale: run python -m grpc_tools.protoc -Icommon/bus --python_out=common/bus common/bus/lanebus.proto"

"""The CPU wake-up latency request the lockstep nodes hold (vbi_common/latency.py)."""

import os
import struct

import pytest

from vbi_common.latency import CpuLatencyRequest


def test_cpu_latency_request_holds_the_value_and_fails_softly(tmp_path):
    device = tmp_path / "cpu_dma_latency"
    device.write_bytes(b"")
    with CpuLatencyRequest(0, device) as request:
        assert request.active and request.reason == ""
        assert device.read_bytes() == struct.pack("=i", 0)
    assert not request.active
    request.close()
    missing = CpuLatencyRequest(0, tmp_path / "absent")
    assert not missing.active and "absent" in missing.reason and "No such file" in missing.reason
    device.chmod(0o400)
    if os.geteuid() != 0:  # root writes through the mode bits
        refused = CpuLatencyRequest(0, device)
        assert not refused.active and "Permission denied" in refused.reason
    with pytest.raises(ValueError, match="latency_us"):
        CpuLatencyRequest(-1, device)

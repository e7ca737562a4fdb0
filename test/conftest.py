"""Shared fixtures: the paper scenario and an isolated ROS domain per DDS test."""

from pathlib import Path

import pytest

from vbi.ros.ros_env import DomainLease, localhost_environment
from vbi_common.scenario import load_scenario

ROOT = Path(__file__).resolve().parent.parent
PAPER_SCENARIO = ROOT / "msg_config" / "paper_three_span.yaml"


@pytest.fixture(scope="session")
def paper_scenario():
    return load_scenario(PAPER_SCENARIO)


@pytest.fixture(scope="module")
def module_ros_environment():
    """One isolated domain shared by the tests of a module (for runs reused across tests)."""
    with DomainLease() as lease:
        yield localhost_environment(lease.domain_id)


@pytest.fixture
def ros_environment():
    """Environment for child processes: its own ROS_DOMAIN_ID and the LOCALHOST discovery range."""
    with DomainLease() as lease:
        yield localhost_environment(lease.domain_id)

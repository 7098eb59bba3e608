"""Test-wide settings: ROS traffic stays on loopback, logs stay out of $HOME, and every test
that starts ROS gets its own ROS_DOMAIN_ID so parallel runs cannot cross-talk."""
from __future__ import annotations

import itertools
import os
import tempfile

import pytest

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
_LOGS = tempfile.mkdtemp(prefix='pmlsm-test-ros-')
os.environ.setdefault('ROS_LOG_DIR', os.path.join(_LOGS, 'log'))
os.environ.setdefault('ROS_HOME', os.path.join(_LOGS, 'home'))
os.environ.setdefault('MPLBACKEND', 'Agg')

# Domains 1-60 belong to the graph tests (the recorder tests use 61-101; above 101 Fast DDS's
# ports fall into Linux's ephemeral range); the start depends on the pid so that two pytest
# sessions on one machine are unlikely to pick the same ones.
_DOMAINS = itertools.count()
_BASE = os.getpid() % 60


@pytest.fixture
def ros_domain() -> int:
    """A ROS_DOMAIN_ID in 1..60 not used by any other test of this session."""
    return 1 + (_BASE + 11 * next(_DOMAINS)) % 60


@pytest.fixture
def ros_domain_factory():
    """Draws further ROS_DOMAIN_IDs in 1..99 (e.g. a second domain for an isolation test)."""
    return lambda: 1 + (_BASE + 11 * next(_DOMAINS)) % 99

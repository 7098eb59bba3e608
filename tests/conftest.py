"""Test-wide settings: ROS traffic stays on loopback, logs stay out of $HOME, and every test
that starts ROS gets its own ROS_DOMAIN_ID so parallel runs cannot cross-talk."""
from __future__ import annotations

import functools
import os
import tempfile
import weakref
from pathlib import Path

import pytest
from packages import OWNERS, owner_of

from pmlsm_msgs_py.core import dds_profiles
from pmlsm_msgs_py.runtime.domains import claim_domain

dds_profiles.on_this_host(force=True)      # LOCALHOST and loopback UDP only, as every process of the graph
_LOGS = tempfile.mkdtemp(prefix='pmlsm-test-ros-')
os.environ.setdefault('ROS_LOG_DIR', os.path.join(_LOGS, 'log'))
os.environ.setdefault('ROS_HOME', os.path.join(_LOGS, 'home'))
os.environ.setdefault('MPLBACKEND', 'Agg')

# Domains 1-60 belong to the graph tests (the recorder tests use 61-101; above 101 Fast DDS's
# ports fall into Linux's ephemeral range). Each test claims its domains machine-wide
# (pmlsm_msgs_py.runtime.domains: a file lock held until the test ends), so two pytest sessions, a
# benchmark or a launcher running at the same time never share one.


_TESTS = Path(__file__).resolve().parent


def pytest_addoption(parser):
    parser.addoption('--package', choices=sorted(OWNERS), default=None,
                     help="run only this package's modules of the suite (tests/packages.py; what colcon test "
                          'runs for each package)')


def pytest_ignore_collect(collection_path, config):
    """With ``--package``, the modules of the other packages are not collected at all."""
    package = config.getoption('package')
    if package is None or collection_path.suffix != '.py' or not collection_path.name.startswith('test_'):
        return None
    try:
        module = collection_path.resolve().relative_to(_TESTS).as_posix()
    except ValueError:
        return None
    return True if owner_of(module) != package else None


@pytest.fixture
def ros_domain():
    """A ROS_DOMAIN_ID in 1..60 that no other run on this machine holds during the test."""
    with claim_domain(1, 60) as claim:
        yield claim.domain_id


@pytest.fixture
def context(ros_domain):
    """An rclpy Context of its own on the test's domain (nodes built in the test process;
    :func:`ros_left_as_found` destroys what the test leaves)."""
    import rclpy
    from rclpy.context import Context
    ctx = Context()
    rclpy.init(context=ctx, domain_id=ros_domain)
    yield ctx
    ctx.try_shutdown()        # the test may have shut it down itself
    ctx.destroy()             # the participant leaves the domain now, not when it is collected


@pytest.fixture
def participants(ros_domain):
    """``make()``: a new rclpy Context on the test's domain, a DDS participant of its own as a
    process would have (each shut down and destroyed when the test ends)."""
    import rclpy
    from rclpy.context import Context
    made = []

    def make():
        ctx = Context()
        rclpy.init(context=ctx, domain_id=ros_domain)
        made.append(ctx)
        return ctx

    yield make
    for ctx in made:
        ctx.try_shutdown()
        ctx.destroy()


def spin_until(executor, done, timeout_s: float, what: str) -> None:
    """Spin ``executor`` until ``done()``, at most ``timeout_s``; fails naming ``what``."""
    import time
    deadline = time.monotonic() + timeout_s
    while not done():
        if time.monotonic() > deadline:
            raise AssertionError(f'{what}: not within {timeout_s} s')
        executor.spin_once(timeout_sec=0.02)


@pytest.fixture(name='spin_until')
def spin_until_fixture():
    """:func:`spin_until`, for tests."""
    return spin_until


@pytest.fixture(autouse=True)
def ros_left_as_found(monkeypatch):
    """Every rclpy node and context a test builds in this process is destroyed when the test
    ends, also where the test failed before its own clean-up: a node left alive (held by the
    failure's traceback) keeps its context's participant on the domain, which the next test
    then claims and finds taken (a fresh clone's run on 2026-12-24: one failing test's
    /axis2 failed the 14 fault cases after it). The default context is left alone."""
    from rclpy.context import Context
    from rclpy.impl.implementation_singleton import rclpy_implementation
    from rclpy.node import Node
    from rclpy.utilities import get_default_context
    nodes: weakref.WeakSet = weakref.WeakSet()
    contexts: weakref.WeakSet = weakref.WeakSet()
    node_init, context_init = Node.__init__, Context.init

    def tracked_node_init(self, *args, **kwargs):
        node_init(self, *args, **kwargs)
        nodes.add(self)

    def tracked_context_init(self, *args, **kwargs):
        context_init(self, *args, **kwargs)
        contexts.add(self)

    monkeypatch.setattr(Node, '__init__', functools.wraps(node_init)(tracked_node_init))
    monkeypatch.setattr(Context, 'init', functools.wraps(context_init)(tracked_context_init))
    yield
    default = get_default_context()
    try:
        for node in list(nodes):
            if node.context is not default:
                node.destroy_node()   # a second destroy (the test's own) is harmless
    finally:
        for ctx in list(contexts):
            if ctx is default:
                continue
            try:
                ctx.try_shutdown()
                ctx.destroy()
            except rclpy_implementation.InvalidHandle:   # destroyed by the test already
                pass


@pytest.fixture
def reap(tmp_path):
    """After the test, kill any process still running from its run directory."""
    from pmlsm_sim.commands.procs import reap as reap_run
    yield
    reap_run(tmp_path)


@pytest.fixture
def ros_domain_factory():
    """Claims further ROS_DOMAIN_IDs in 1..99 (e.g. a second domain for an isolation test)."""
    claims = []

    def draw() -> int:
        claims.append(claim_domain(1, 99))
        return claims[-1].domain_id

    yield draw
    for claim in claims:
        claim.release()


@pytest.fixture(autouse=True)
def signal_handlers_left_as_found():
    """SIGINT's and SIGTERM's handlers and the signal mask are put back as they were after
    every test, with a warning naming it if it changed them: an ignored SIGINT is inherited by
    every process a later test starts, and a launcher deaf to Ctrl-C hangs its test (seen
    2026-12-18 with the suite run as a background job, whose SIGINT the shell ignores;
    pmlsm's entry point now takes SIGINT back whatever it inherits)."""
    import signal
    before = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, [])
    yield
    after = {sig: signal.getsignal(sig) for sig in before}
    mask_after = signal.pthread_sigmask(signal.SIG_SETMASK, mask)
    for sig, handler in before.items():
        signal.signal(sig, handler)
    # Restored above either way; said, so that the test that changed them can be found.
    if after != before or mask_after != mask:
        import warnings
        warnings.warn(f'the test left SIGINT/SIGTERM changed: handlers {after} (were {before}), mask {mask_after} '
                      f'(was {mask}); restored')

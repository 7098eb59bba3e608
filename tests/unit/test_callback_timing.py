"""pmlsm_msgs_py.runtime.callback_timing: ring-buffer percentiles against numpy on the same data,
the wrap-around, the timed wrapper, the committed arrays and the control-period figures."""
import inspect

import numpy as np
import pytest

from pmlsm_msgs_py.runtime.callback_timing import CallbackTimes, NoTiming, callback_timing, committed, period_figures


def _fill(times: CallbackTimes, name: str, values: np.ndarray) -> None:
    for v in values:
        times.add(name, int(v))


@pytest.mark.parametrize('n', [1, 7, 100, 1000])
def test_percentiles_match_numpy_before_the_buffer_is_full(n):
    rng = np.random.default_rng(n)
    values = rng.integers(1_000, 5_000_000, n)
    times = CallbackTimes(capacity=1000)
    _fill(times, 'cb', values)
    r = times.report()['cb']
    us = values / 1e3
    assert r['calls'] == n and r['window'] == n
    assert r['p50'] == pytest.approx(np.percentile(us, 50), rel=0, abs=1e-9)
    assert r['p99'] == pytest.approx(np.percentile(us, 99), rel=0, abs=1e-9)
    assert r['max'] == pytest.approx(us.max()) and r['max_ever'] == pytest.approx(us.max())


@pytest.mark.parametrize('n', [1001, 2500, 10_007])
def test_after_wrapping_the_window_is_the_last_capacity_calls(n):
    rng = np.random.default_rng(n)
    values = rng.lognormal(11, 1, n).astype(np.int64)
    values[3] = 10**9                                  # an early outlier that leaves the window
    times = CallbackTimes(capacity=1000)
    _fill(times, 'cb', values)
    window = values[-1000:]
    np.testing.assert_array_equal(times.durations_ns('cb'), window)
    r = times.report()['cb']
    assert r['calls'] == n and r['window'] == 1000
    assert r['p50'] == pytest.approx(np.percentile(window / 1e3, 50), rel=0, abs=1e-9)
    assert r['p99'] == pytest.approx(np.percentile(window / 1e3, 99), rel=0, abs=1e-9)
    assert r['max'] == pytest.approx(window.max() / 1e3)
    assert r['max_ever'] == pytest.approx(1e6)         # the largest ever is kept apart


def test_names_are_kept_apart_and_the_buffer_does_not_grow():
    times = CallbackTimes(capacity=16)
    row = times._slot('a')[0]
    for k in range(100):
        times.add('a', k)
        times.add('b', 1000 + k)
    assert times._slot('a')[0] is row and row.size == 16          # the same preallocated row
    np.testing.assert_array_equal(times.durations_ns('a'), np.arange(84, 100))
    np.testing.assert_array_equal(times.durations_ns('b'), np.arange(1084, 1100))


def test_wrap_times_calls_keeps_the_signature_and_records_raises():
    times = CallbackTimes(capacity=8)

    def on_msg(msg):
        if msg == 'bad':
            raise ValueError(msg)
        return msg * 2

    timed = times.wrap('on_msg', on_msg)
    assert timed(3) == 6
    with pytest.raises(ValueError):
        timed('bad')
    assert list(inspect.signature(timed).parameters) == ['msg']      # rclpy inspects callbacks
    r = times.report()['on_msg']
    assert r['calls'] == 2 and r['p50'] >= 0 and r['max_ever'] >= r['max'] >= r['p99'] >= r['p50']


def test_a_name_never_called_and_timing_off():
    times = CallbackTimes(capacity=4)
    times.wrap('idle', lambda: None)
    assert times.report()['idle'] == {'calls': 0, 'window': 0, 'p50': None, 'p99': None, 'max': None,
                                      'max_ever': None, 'first': []}
    off = callback_timing(False)
    fn = lambda: 1                                   # noqa: E731
    assert isinstance(off, NoTiming) and off.wrap('x', fn) is fn and off.report() is None
    assert isinstance(callback_timing(True, 4), CallbackTimes)
    with pytest.raises(ValueError):
        CallbackTimes(0)


def test_committed_is_zeroed():
    a = committed((1000, 3))
    b = committed(10, dtype=bool)
    assert a.shape == (1000, 3) and a.dtype == float and not a.any()
    assert b.dtype == bool and not b.any()
    assert committed(0, dtype=np.int64).size == 0


def test_period_figures_against_numpy():
    rng = np.random.default_rng(1)
    intervals = 1_000_000 + rng.integers(-200_000, 3_000_000, 5000)
    ticks = np.concatenate([[0], np.cumsum(intervals)])
    f = period_figures(ticks, 1_000_000)
    us = intervals / 1e3
    dev = np.abs(us - 1000.0)
    assert f['period_us']['p50'] == pytest.approx(np.percentile(us, 50))
    assert f['period_us']['p99'] == pytest.approx(np.percentile(us, 99))
    assert f['period_us']['min'] == pytest.approx(us.min()) and f['period_us']['max'] == pytest.approx(us.max())
    assert f['period_jitter_us']['p50'] == pytest.approx(np.percentile(dev, 50))
    assert f['period_jitter_us']['p99'] == pytest.approx(np.percentile(dev, 99))
    assert f['period_jitter_us']['max'] == pytest.approx(dev.max())
    assert period_figures(np.array([5]), 1_000_000)['period_jitter_us']['p50'] is None


def test_the_first_calls_are_reported_while_the_ring_holds_them():
    times = CallbackTimes(capacity=16)
    for d in range(1000, 21000, 1000):          # 20 calls of 1..20 us into a ring of 16
        times.add('cb', d)
        if d == 10000:
            assert times.report()['cb']['first'] == [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0]
    assert times.report()['cb']['first'] is None                  # overwritten: not reported

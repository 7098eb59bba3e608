"""The viewer's parameter calls (pmlsm_sim.view.params._wait): the first answer to any of the
requests sent counts, however late, within the call's time-out; none within it is an error
naming the call. On a clock of the test's own: each request is answered after a delay the
test chooses, by a timer thread."""
from __future__ import annotations

import threading
import time

import pytest
from rclpy.task import Future

from pmlsm_sim.view import params


def _answering(delays_s: list[float], answers: list[str]):
    """A call whose n-th request is answered with ``answers[n]`` after ``delays_s[n]``."""
    sent: list[float] = []

    def call() -> Future:
        n = len(sent)
        sent.append(time.monotonic())
        future = Future()
        if delays_s[n] is not None:
            timer = threading.Timer(delays_s[n], future.set_result, args=(answers[n],))
            timer.daemon = True             # a late one must not keep the interpreter
            timer.start()
        return future
    return call, sent


def test_an_answer_that_comes_after_the_next_request_counts(monkeypatch):
    monkeypatch.setattr(params, 'RESEND_S', 0.1)
    # The first request's answer comes 0.25 s after it, after the second and third have gone
    # (the old rule took only the newest request's answer and never returned here).
    call, sent = _answering([0.25, 10.0, 10.0, 10.0], ['first', 'second', 'third', 'fourth'])
    assert params._wait(call, 'get_parameters', timeout_s=2.0) == 'first'
    assert len(sent) == 3


def test_the_newest_answer_counts_when_it_comes_first(monkeypatch):
    monkeypatch.setattr(params, 'RESEND_S', 0.1)
    call, sent = _answering([None, 0.01], ['lost', 'second'])      # the first answer was lost
    assert params._wait(call, 'get_parameters', timeout_s=2.0) == 'second' and len(sent) == 2


def test_no_answer_within_the_time_out_names_the_call(monkeypatch):
    monkeypatch.setattr(params, 'RESEND_S', 0.05)
    call, sent = _answering([None] * 100, [''] * 100)
    start = time.monotonic()
    with pytest.raises(params.ParameterError, match=r'describe: no answer within 0.3 s'):
        params._wait(call, 'describe', timeout_s=0.3)
    assert 0.3 <= time.monotonic() - start < 5.0 and len(sent) >= 2       # sent again while it waited

"""g1stack.sampler.SamplerThread: the thread the pelvis monitor, the pelvis recorder and the view's feed share."""

from __future__ import annotations

import threading

import pytest

from g1stack.sampler import SamplerThread


class Counting(SamplerThread):
    """Samples ``limit`` times, then reports its source gone."""

    def __init__(self, limit: int, period_s: float = 0.001) -> None:
        super().__init__(period_s, "test-sampler")
        self.limit, self.calls = limit, 0
        self.threads: set[str] = set()

    def sample(self) -> bool:
        self.calls += 1
        self.threads.add(threading.current_thread().name)
        return self.calls < self.limit


def test_a_sampler_stops_on_its_own_when_sample_says_the_source_is_gone() -> None:
    sampler = Counting(limit=3).start()
    sampler._thread.join(timeout=5.0)
    assert not sampler._thread.is_alive()
    assert sampler.calls == 3  # the False of the third call ended it: no fourth
    assert sampler.threads == {"test-sampler"}  # on its own named thread
    assert sampler._thread.daemon  # never keeps the interpreter alive


def test_stop_ends_a_running_sampler_and_may_be_called_again() -> None:
    sampler = Counting(limit=10**9, period_s=0.005).start()
    sampler.stop(timeout_s=5.0)
    assert not sampler._thread.is_alive()
    calls = sampler.calls
    sampler.stop()
    assert sampler.calls == calls  # stopped means stopped


def test_stop_before_start_does_nothing() -> None:
    sampler = Counting(limit=1)
    sampler.stop()
    assert sampler.calls == 0


@pytest.mark.parametrize("period", [0.0, -1.0, float("nan")])
def test_a_period_that_is_not_positive_is_refused(period: float) -> None:
    with pytest.raises(ValueError, match="period must be > 0 s"):
        Counting(limit=1, period_s=period)


def test_the_base_sample_must_be_overridden() -> None:
    with pytest.raises(NotImplementedError):
        SamplerThread(0.01, "bare").sample()

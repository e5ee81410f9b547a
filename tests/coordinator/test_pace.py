"""The real-time factor: down when the run lags, back up after calm windows, offsets between clocks ignored."""

import pytest

from reformation.coordinator import pace
from reformation.coordinator.pace import Pace

MS = 1_000_000


def _window(p: Pace, t: float, lags_s: list[float]) -> float | None:
    for lag in lags_s:
        p.lag(lag)
    return p.decide(t)


def test_slows_down_when_the_90th_percentile_lag_is_high_and_recovers_after_calm_windows():
    p = Pace()
    assert p.decide(0.0) is None                               # the first call opens the window
    assert _window(p, 1.0, [0.5] * 20) == pace.SLOW_DOWN
    assert _window(p, 2.0, [0.5] * 20) == pace.SLOW_DOWN ** 2
    assert p.lowest == pace.SLOW_DOWN ** 2
    t, ups = 2.0, []
    for _ in range(30):
        t += 1.0
        f = _window(p, t, [0.01] * 20)
        if f is not None:
            ups.append(f)
    assert ups and ups[-1] == 1.0 and all(a < b for a, b in zip(ups, ups[1:]))
    assert p.lowest == pace.SLOW_DOWN ** 2


def test_a_few_late_samples_do_not_slow_the_run():
    p = Pace()
    p.decide(0.0)
    assert _window(p, 1.0, [0.01] * 95 + [2.0] * 5) is None
    assert p.factor == 1.0


def test_never_below_the_floor_and_nothing_decided_within_a_window():
    p = Pace()
    p.decide(0.0)
    assert _window(p, 0.5, [9.0] * 10) is None
    t = 0.5
    for _ in range(50):
        t += 1.0
        _window(p, t, [9.0] * 10)
    assert p.factor == pace.FLOOR


def test_delivery_lag_is_the_excess_over_each_senders_least_delay():
    p = Pace()
    p.decide(0.0)
    # robot 1's clock is 5 s ahead of ours, robot 2's 3 s behind: only the queueing (400 ms) counts
    for k in range(10):
        p.delivery(1, receive_ns=k * 1000 * MS, stamp_ns=k * 1000 * MS + 5000 * MS)
        p.delivery(2, receive_ns=k * 1000 * MS, stamp_ns=k * 1000 * MS - 3000 * MS)
    assert p.decide(1.0) is None
    for k in range(20):
        p.delivery(1, receive_ns=(20 + k) * 1000 * MS + 400 * MS, stamp_ns=(20 + k) * 1000 * MS + 5000 * MS)
    assert p.decide(2.0) == pace.SLOW_DOWN
    assert abs(p.last_lag_p90_s - 0.4) < 1e-9


def test_disabled_keeps_factor_one():
    p = Pace(enabled=False)
    p.decide(0.0)
    assert _window(p, 1.0, [5.0] * 10) is None and p.factor == 1.0


def test_measuring_only_reports_the_lag_and_keeps_the_factor():
    p = Pace()
    p.decide(0.0, adjust=False)
    assert _window(p, 1.0, []) is None
    for lag in [2.0] * 10:
        p.lag(lag)
    assert p.decide(2.0, adjust=False) is None
    assert p.factor == 1.0 and p.last_lag_p90_s == 2.0


def test_one_stand_still_of_the_coordinators_loop_slows_the_clock():
    """A 0.8 s freeze with few late states behind it (robots stopped at the ends of short grants) is behind."""
    from reformation.coordinator.pace import Pace

    p = Pace()
    p.decide(0.0)
    for _ in range(50):
        p.lag(0.0)
    p.stall(0.8)
    assert p.decide(1.1) == pytest.approx(0.7) and p.last_lag_p90_s == pytest.approx(0.8)
    for _ in range(50):
        p.lag(0.0)
    assert p.decide(2.2) is None                       # the stand-still counts for its window only

"""Snapshots of the main screen at 120 x 40 on deterministic sources (pytest-textual-snapshot).

Regenerate with ``pytest tests/tui/test_snapshots.py --snapshot-update`` and look at the SVGs.
"""

from __future__ import annotations

from reformation.bench.dashboard import fleet_setup, fleet_state
from reformation.tui.app import make_app
from reformation.tui.synthetic import T0_NS, Sample, synthetic_run
from tests.tui.conftest import FakeSource, replay_of, samples_until

SIZE = (120, 40)


async def _settle(pilot) -> None:
    await pilot.pause()
    pilot.app.frame(force=True)
    await pilot.pause()


def test_live_main_screen(snap_compare):
    """The demo run 2.5 s in: one robot waiting after giving way, one lost, the idle one taking over."""
    app = make_app(FakeSource(samples_until(2.5), T0_NS + int(2.5e9)))
    assert snap_compare(app, terminal_size=SIZE, run_before=_settle)


def test_replay_main_screen_with_timeline(snap_compare):
    """The demo recording paused near its end: arrivals, the timeline with event marks."""
    src = replay_of(synthetic_run(), playing=False)
    src.seek_to(9.0)
    assert snap_compare(make_app(src), terminal_size=SIZE, run_before=_settle)


def test_fifty_robots_on_a_400_by_100_m_map(snap_compare):
    """50 robots mid-way through a 400 m x 100 m map, robot 12 selected."""
    setup = fleet_setup("bench", 50)
    samples = [Sample("setup", setup, T0_NS)]
    for step in range(0, 1500, 25):                       # trails: a state every 2.5 simulated s
        t = step / 10
        for r in range(50):
            samples.append(Sample("state", fleet_state(setup, r, t), T0_NS + step * 10_000_000 + r))
    app = make_app(FakeSource(samples, T0_NS + 15_000_000_000))

    async def select_12(pilot):
        await _settle(pilot)
        pilot.app._select(12)
        await _settle(pilot)

    assert snap_compare(app, terminal_size=SIZE, run_before=select_12)

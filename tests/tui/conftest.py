"""Shared helpers for the dashboard tests: the demo run, a fake source, a fixture recording."""

from __future__ import annotations

import pytest

from reformation.tui.sources import QueueSource, ReplaySource
from reformation.tui.synthetic import T0_NS, Sample, synthetic_run, write_recording


class FakeSource(QueueSource):
    """Delivers a fixed list of samples when started; its clock is frozen (deterministic views)."""

    title = "fake"

    def __init__(self, samples: list[Sample], now_ns: int):
        super().__init__()
        self.samples = samples
        self._now = now_ns
        self.stopped = False

    def start(self, notify) -> None:
        super().start(notify)
        for s in self.samples:
            self.push(s.msg, s.recv_ns)

    def now_ns(self) -> int:
        return self._now

    def stop(self) -> None:
        self.stopped = True


def samples_until(wall_s: float) -> list[Sample]:
    """The demo run up to ``wall_s`` seconds after its start."""
    limit = T0_NS + int(wall_s * 1e9)
    return [s for s in synthetic_run() if s.recv_ns <= limit]


@pytest.fixture
def demo_samples() -> list[Sample]:
    return synthetic_run()


@pytest.fixture
def fake_source() -> FakeSource:
    """The demo run frozen 2.5 s after its start (robot 3 waiting, robot 1 lost, robot 4 on its way)."""
    return FakeSource(samples_until(2.5), T0_NS + int(2.5e9))


@pytest.fixture
def fixture_recording(tmp_path):
    """The demo run written by protocol.recording.RecordingWriter, as a file path."""
    path = tmp_path / "demo.mcap"
    with open(path, "wb") as f:
        write_recording(f, synthetic_run())
    return path


def replay_of(samples: list[Sample], **kw) -> ReplaySource:
    return ReplaySource([(s.msg, s.recv_ns) for s in samples], title="demo", **kw)

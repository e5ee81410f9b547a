"""The summary ``reform run`` prints, for a run that ended before its setup or any plan was recorded."""

from __future__ import annotations

from reformation.analysis.metrics import DEFAULT_RADIUS
from reformation.analysis.summary import format_summary, summarize
from reformation.protocol.kinds import RobotMode
from tests.reformation.analysis.cases import state, write_messages


def _discovery_only(path) -> None:
    """Two robots heard at discovery, 0.8 m apart (they do not touch at r = 0.4 m), then the run failed."""
    with open(path, "wb") as f:
        write_messages(f, [state(r, 0.0, 0.8 * r, 0.0, RobotMode.STARTING) for r in (0, 1)]
                       + [state(r, 0.0, 0.8 * r, 0.0, RobotMode.STARTING) for r in (0, 1)])


def test_without_a_recorded_radius_the_scenarios_radius_judges_contacts(tmp_path):
    path = tmp_path / "discovery.mcap"
    _discovery_only(path)
    assert 2 * DEFAULT_RADIUS > 0.8                 # the fallback would call them touching
    guessed = summarize(path)
    assert guessed["collisions"] == 1 and any("no robot radius recorded" in w for w in guessed["warnings"])
    assert "no robot radius recorded" in format_summary(guessed)
    told = summarize(path, radius_m=0.4)
    assert told["collisions"] == 0 and not any("radius" in w for w in told["warnings"])

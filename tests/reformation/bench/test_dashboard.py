"""``reform bench dashboard`` runs and checks that every state sent was applied (figures are printed, not asserted)."""

from __future__ import annotations

import pytest

from reformation.cli import main

pytestmark = pytest.mark.timeout(180)


def test_the_bench_applies_every_state_it_sends(capsys):
    assert main(["bench", "dashboard", "--seconds", "0.5", "--robots", "5"]) == 0
    out = capsys.readouterr().out
    assert "5 robots x 10 Hz state" in out and "process CPU" in out and "of which feeder" in out
    assert "every one applied" in out

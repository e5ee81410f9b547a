"""``reform bench scale``'s rows over MovingAI .scen files: each the plan ``reform plan --scen`` makes, and the
published TSWAP figure beside them, labelled as such."""

from __future__ import annotations

import argparse
import shutil

import pytest

from reformation.bench.scale import SCEN_AGENTS, _scen_figures, scen_rows
from tests.shared_data import MOVINGAI

pytestmark = pytest.mark.skipif(not (MOVINGAI / "random-32-32-10.map").is_file(),
                                reason=f"shared MovingAI maps not found at {MOVINGAI}")


def test_a_row_per_file_and_agent_count_it_has_lines_for(tmp_path, capsys):
    for name in ("random-32-32-10.map", "random-32-32-10-random-1.scen"):
        shutil.copy(MOVINGAI / name, tmp_path / name)
    rows = list(scen_rows(str(tmp_path), [100, 400, 500]))
    assert [(r["scen"], r["agents"]) for r in rows] == [("random-32-32-10-random-1.scen", 100),
                                                       ("random-32-32-10-random-1.scen", 400)]   # 461 lines
    assert rows[0]["lines"] == 461 and rows[0]["cells"] == 1024 and rows[0]["planning_s"] > 0
    figures: dict = {}
    args = argparse.Namespace(movingai=str(tmp_path), scen_agents="100", quick=False)
    _scen_figures(args, figures, print)
    out = capsys.readouterr().out
    assert "optimal random-32-32-10-random-1.scen (random-32-32-10.map, 1024 cells), first 100 of 461 lines: " \
           "planning" in out
    assert "TSWAP's published figure" in out and "not measured here" in out and "91 ms" in out
    assert figures["scen"][0]["grid_total_m"] == pytest.approx(rows[0]["grid_total_m"])
    assert SCEN_AGENTS == tuple(range(100, 1001, 100))


def test_no_folder_is_one_line(tmp_path, capsys):
    _scen_figures(argparse.Namespace(movingai=str(tmp_path / "none"), scen_agents="100", quick=False), {}, print)
    assert "skipped, no folder" in capsys.readouterr().out

"""``reform bench objectives``: its rows hold what each objective promises (figures, not times)."""

from __future__ import annotations

from reformation.bench import objectives


def test_rows_show_each_objective_winning_its_own_figure():
    rows = objectives.table4_rows(quick=True)
    assert [r["scenario"] for r in rows] == ["paper-1:46x50", "paper-2:46x50", "paper-3:46x50"]
    for r in rows:
        s, mk, sq = r["sum"], r["makespan"], r["squares"]
        # on the geodesics the planner minimises: each objective is best at its own figure
        assert s["grid_total_m"] <= min(mk["grid_total_m"], sq["grid_total_m"]) + 1e-9
        assert mk["grid_longest_m"] <= min(s["grid_longest_m"], sq["grid_longest_m"]) + 1e-9
        assert mk["grid_longest_m"] < s["grid_longest_m"]       # these maps have a long straggler
    lines = objectives.length_table(rows)
    assert len(lines) == 2 + len(rows) and lines[0].count("|") == lines[2].count("|")


def test_run_table_reads_run_summaries():
    runs = {"sum": {"complete": True, "makespan_s": 101.0, "plan_total_length": 1379.2, "plan_longest_length": 95.5,
                    "total_executed_length": 1480.0, "collisions": 0, "yields": 9, "wall_s": 15.0,
                    "objective_recorded": "sum"},
            "makespan": {"complete": False, "exit_code": 1, "wall_s": 40.0}}
    lines = objectives.run_table(runs)
    assert "| sum (sum) | True | 101.0 | 1379.2 | 95.5 |" in lines[2]
    assert lines[3].startswith("| makespan (-) | False | - |")

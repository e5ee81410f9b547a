"""``reform bench table4``: a quick one-row run writes markdown, CSV and JSON with eq. 18-19."""

from __future__ import annotations

import argparse
import csv
import json

import pytest

from reformation.bench import table4
from reformation.protocol.errors import ScenarioError


def parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    table4.configure(parser)
    return parser.parse_args(argv)


def test_quick_row_writes_markdown_csv_and_json(tmp_path, capsys):
    out_csv, out_json = tmp_path / "t4.csv", tmp_path / "t4.json"
    args = parse(["--quick", "--only", "paper-3:26x29", "--seed", "2", "--csv-out", str(out_csv),
                  "--json-out", str(out_json)])
    assert table4.run(args) == 0
    captured = capsys.readouterr()
    assert "| paper-3 | 26 x 29 |" in captured.out
    assert "98.70" in captured.out                     # the paper's eta_T for that row, beside ours
    assert "%" in captured.err                         # the progress bar
    rows = list(csv.DictReader(out_csv.open()))
    assert len(rows) == 1 and tuple(rows[0]) == table4.COLUMNS
    doc = json.loads(out_json.read_text())
    assert doc["quick"] is True and doc["seed"] == 2
    assert doc["params"]["ga"]["generations"] == table4.QUICK_PARAMS["ga"]["generations"]
    assert doc["params"]["aco"]["beta"] == 7.0
    (row,) = doc["rows"]
    assert row["eta_T"] == pytest.approx((1 - row["T_E"] / row["T_C"]) * 100)
    assert row["mu_L"] == pytest.approx((row["L_E"] / row["L_C"] - 1) * 100)
    assert row["L_opt"] <= row["L_C"] and row["L_opt"] <= row["L_E"]
    assert row["paper_T_C"] == 7728.40


def test_table_holds_the_nine_published_rows():
    assert len(table4.PAPER_TABLE4) == 9 and len(table4.row_names([])) == 9
    for t_e, t_c, eta, l_e, l_c, mu in table4.PAPER_TABLE4.values():
        assert eta == pytest.approx((1 - t_e / t_c) * 100, abs=0.01)
        assert mu == pytest.approx((l_e / l_c - 1) * 100, abs=0.03)   # the paper rounds L to 0.01 m


def test_unknown_row_is_a_scenario_error():
    with pytest.raises(ScenarioError, match="not a Table 4 row"):
        table4.row_names(["paper-4:26x29"])

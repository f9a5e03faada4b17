"""A report's digest points at its CSV tables instead of holding a second copy of their rows.

``report.json`` stays small (the size of the committed ``report/`` matters), and every reader of
the digest (:func:`~cartpole_lab.report.digests.load_digest`, the README's findings, the presets'
checks) still sees the same rows, of the same types, as the build made.
"""

from __future__ import annotations

import json
import math

from cartpole_lab.agents.presets import Preset, name_problems
from cartpole_lab.csv_tables import column_types, read_table, table_reference, write_table
from cartpole_lab.report.digests import load_digest, load_digests, write_digest

ROWS = [
    {"method": "ddqn", "n": 10, "iqm": 475.5, "p": float("nan"), "steps": float("inf"), "ok": True},
    {"method": "500", "n": 3, "iqm": 1e-5, "p": 0.03, "steps": 12.0, "ok": False},
]
"""Text that looks like a number, integers, floats (NaN and infinity among them) and booleans."""


def test_a_table_reads_back_with_the_kinds_it_was_written_from(tmp_path):
    path = write_table(tmp_path / "t.csv", [*ROWS, {"method": "x", "n": None, "iqm": 2, "tags": [1.5, "a"]}])
    types = column_types([*ROWS, {"method": "x", "n": None, "iqm": 2, "tags": [1.5, "a"]}])
    assert types["method"] == ["str"] and types["n"] == ["int", "none"] and types["iqm"] == ["float", "int"]
    back = read_table(path, types)
    assert back[0]["method"] == "ddqn" and back[1]["method"] == "500"  # text stays text
    assert back[0]["n"] == 10 and back[2]["n"] is None and back[2]["iqm"] == 2 and back[1]["iqm"] == 1e-5
    assert math.isnan(back[0]["p"]) and back[0]["steps"] == math.inf
    assert back[0]["ok"] is True and back[1]["ok"] is False and back[2]["tags"] == [1.5, "a"]


def test_a_table_that_would_not_read_back_gets_no_reference(tmp_path):
    mixed = [{"id": "7"}, {"id": 7}]  # text and a number that look alike in one column
    write_table(tmp_path / "m.csv", mixed)
    assert table_reference(tmp_path, "m.csv", mixed) is None
    write_table(tmp_path / "r.csv", ROWS)
    assert table_reference(tmp_path, "r.csv", ROWS) == {"table": "r.csv", "columns": column_types(ROWS)}


def test_the_digest_holds_references_and_loads_the_rows_back(tmp_path):
    report = tmp_path / "study"
    write_table(report / "tables" / "cost.csv", ROWS)
    write_table(report / "tables" / "questions.csv", [{"id": "7"}, {"id": 7}])
    digest = {
        "name": "study",
        "cost": ROWS,
        "questions": [{"id": "7"}, {"id": 7}],
        "claims": [],
        "headline": [{"method": "no table written"}],
    }
    write_digest(report, digest)
    stored = json.loads((report / "report.json").read_text())
    assert stored["cost"] == {"table": "tables/cost.csv", "columns": column_types(ROWS)}
    assert stored["questions"] == [{"id": "7"}, {"id": 7}]  # kept: it would not read back
    assert stored["headline"] == [{"method": "no table written"}] and stored["claims"] == []
    loaded = load_digest(report)
    assert json.dumps(loaded, sort_keys=True) == json.dumps(digest, sort_keys=True)  # NaN equal to NaN
    assert [d["name"] for d in load_digests(tmp_path)] == ["study"]


def test_a_preset_check_reads_a_referenced_cost_table(tmp_path):
    report = tmp_path / "report" / "k"
    rows = [{"method": "keeps", "stays_solved": True}, {"method": "drops", "stays_solved": False}]
    write_table(report / "tables" / "cost.csv", rows)
    write_digest(report, {"name": "k", "cost": rows})
    assert "table" in json.loads((report / "report.json").read_text())["cost"]
    assert name_problems(Preset("stable-x", "d", "s", report="report/k", method="keeps"), tmp_path) == []
    assert name_problems(Preset("keeps-it", "d", "s", report="report/k", method="drops"), tmp_path) == [
        "keeps-it: the name claims keeping, but in report/k drops does not stay solved"
    ]

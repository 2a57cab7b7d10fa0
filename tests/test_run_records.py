"""benchmarks/run_records.py: a record is measured once, read back after, and sorted by seed."""

from __future__ import annotations

import json

import pytest


@pytest.fixture(scope="module")
def records(benchmark_script):
    return benchmark_script("run_records")


def test_kept_records_are_read_back_and_runs_without_either_are_left_out(records, tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    for name, value in (("jose-s10", 10.0), ("jose-s9", 9.0), ("frechet-s2", 2.0)):
        (out / f"{name}.json").write_text(json.dumps({"run": name, "value": value}))
        (tmp_path / name).mkdir()  # a run directory whose checkpoint has gone
    (tmp_path / "raw-s0").mkdir()  # neither a record nor a checkpoint

    def measure(policy):
        raise AssertionError("a kept record is not measured again")

    runs = [tmp_path / name for name in ("jose-s10", "raw-s0", "jose-s9", "frechet-s2")]
    found = records.measured_runs(runs, out, measure)

    assert [record["run"] for record in found] == ["frechet-s2", "jose-s9", "jose-s10"]
    assert "raw-s0: no record and no local checkpoint" in capsys.readouterr().err
    assert records.cell_and_seed("josepi-det-s12") == ("josepi-det", 12)

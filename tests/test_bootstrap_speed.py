"""``benchmarks/bootstrap_speed.py`` at a tiny budget: every interval is rliable's own."""

from __future__ import annotations

import json


def test_every_statistic_matches_rliables_own_and_the_figures_are_written(
    benchmark_script, tmp_path, capsys
):
    script = benchmark_script("bootstrap_speed")
    out = tmp_path / "speed.json"
    assert script.main(["--reps", "30", "--rounds", "1", "--out", str(out)]) == 0
    result = json.loads(out.read_text())
    statistics = {row["statistic"] for row in result["rows"]}
    assert statistics == {"iqm", "probability_of_improvement", "performance_profile"}
    assert len(result["rows"]) == 3 * len(script.CELLS) * 2  # with and without ties
    assert all(row["identical"] and row["seconds_ours"] > 0 for row in result["rows"])
    assert "--reps 30" in result["command"] and result["machine"]
    assert "identical: True" in capsys.readouterr().out

"""benchmarks/state_dependence_payoff.py: its figures are the committed files' own numbers."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest


@pytest.fixture(scope="module")
def payoff_module(benchmark_script):
    return benchmark_script("state_dependence_payoff")


def _check(path: Path, manifold, frechet, spread: float) -> None:
    per_state = {
        "manifold": {"reach_normalised": manifold},
        "frechet": {"reach_normalised": frechet},
    }
    path.write_text(json.dumps({"oracle_spread": spread, "check": {"per_state": per_state}}))


def test_the_margins_are_paired_over_states_and_only_jose_and_frechet_runs_count(
    payoff_module, tmp_path
):
    checks = tmp_path / "checks"
    checks.mkdir()
    _check(checks / "jose-s0.json", [0.9, 0.7, 0.8], [0.5, 0.6, 0.1], 0.4)
    _check(checks / "frechet-s1.json", [0.6, 0.6], [0.7, 0.3], 0.2)
    _check(checks / "raw-s0.json", [9.0], [-9.0], 9.0)  # another cell: left out
    (checks / "play.json").write_text(json.dumps({"oracle_spread": 0.5}))
    cells = {"jose": {"seeds": [0, 1, 2]}, "frechet": {"seeds": [0, 1]}}
    gain = {"jose": {"frechet": {"return_auc": [0.7, 0.5, 0.9], "solved_auc": [0.6, 0.2, 0.8]}}}
    (tmp_path / "comparison.json").write_text(json.dumps({"cells": cells, "improvement": gain}))
    files = payoff_module.TaskFiles("Task", "checks", "comparison.json")

    row = payoff_module.payoff(files, "solved_auc", root=tmp_path)
    margins = [np.mean([0.4, 0.1, 0.7]), np.mean([-0.1, 0.3])]
    assert sorted(row["runs"]) == ["frechet-s1", "jose-s0"]
    assert row["margin"] == pytest.approx(np.mean(margins))
    assert (row["margin_low"], row["margin_high"]) == pytest.approx((min(margins), max(margins)))
    assert row["manifold_reach"] == pytest.approx(np.mean([0.8, 0.6]))
    assert row["oracle_spread"] == pytest.approx(0.3) and row["play_oracle_spread"] == 0.5
    assert row["improvement"] == {
        "point": 0.6,
        "low": 0.2,
        "high": 0.8,
        "seeds": {"jose": 3, "frechet": 2},
    }
    assert "| Task | 2 | 0.30 (0.50) | 0.70 |" in payoff_module.markdown([row], "solved_auc")

    with pytest.raises(ValueError, match="final return"):
        payoff_module.payoff(files, "return_final", root=tmp_path)

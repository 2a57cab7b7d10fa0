"""benchmarks/improvement_at_a_glance.py: each row is its comparison.json's own numbers."""

from __future__ import annotations

import json

import pytest


@pytest.fixture(scope="module")
def glance(benchmark_script):
    return benchmark_script("improvement_at_a_glance")


def _comparison(path, improvement, seeds):
    cells = {label: {"seeds": list(range(n))} for label, n in seeds.items()}
    path.write_text(json.dumps({"cells": cells, "improvement": improvement}))


def test_a_row_reads_its_reference_over_its_control_and_bolds_only_a_ci_above_half(
    glance, tmp_path
):
    gain = {
        "jose": {
            "raw": {"return_auc": [0.9, 0.6, 1.0], "solved_auc": [0.7, 0.5, 0.9]},
            "frechet": {"return_auc": [0.4, 0.1, 0.7], "solved_auc": [0.3, 0.0, 0.6]},
        }
    }
    _comparison(tmp_path / "comparison.json", gain, {"jose": 4, "raw": 3, "frechet": 2})
    over_raw = glance.Contrast("Task", "SAC", "comparison.json", "jose", "raw", "raw")
    over_fixed = glance.Contrast("Task", "SAC", "comparison.json", "jose", "frechet", "fixed")

    rows = [glance.improvement(over_raw, root=tmp_path), glance.improvement(over_fixed, tmp_path)]

    assert rows[0]["return_auc"] == {"point": 0.9, "low": 0.6, "high": 1.0}
    assert rows[1]["solved_auc"] == {"point": 0.3, "low": 0.0, "high": 0.6}
    assert rows[0]["seeds"] == {"jose": 4, "raw": 3}
    table = glance.markdown(rows)
    assert "| 4 v 3 | **0.90 [0.60, 1.00]** | 0.70 [0.50, 0.90] |" in table  # 0.5 is not above
    assert "| 4 v 2 | 0.40 [0.10, 0.70] | 0.30 [0.00, 0.60] |" in table
    assert glance.figure(rows, tmp_path / "glance.png").stat().st_size > 0


def test_a_missing_reference_names_the_aggregate_that_writes_it(glance, tmp_path):
    _comparison(tmp_path / "comparison.json", {"jose": {}}, {"jose": 1})
    missing = glance.Contrast("Task", "SAC", "comparison.json", "josepi", "raw", "raw")
    with pytest.raises(ValueError, match="--reference josepi"):
        glance.improvement(missing, root=tmp_path)


def test_every_contrast_is_in_the_committed_comparisons(glance):
    for contrast in glance.CONTRASTS:
        row = glance.improvement(contrast)
        for score in glance.SCORES:
            value = row[score]
            assert 0.0 <= value["low"] <= value["point"] <= value["high"] <= 1.0, contrast

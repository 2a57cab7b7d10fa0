"""benchmarks/soak.py on a tiny budget: rows, columns, segments, summary and plot."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest


@pytest.fixture(scope="module")
def soak(benchmark_script):
    return benchmark_script("soak")


def _check_rows(soak, path: Path, steps: list[int], capacity: int) -> dict[str, np.ndarray]:
    header = path.read_text().splitlines()[0].split(",")
    assert tuple(header) == soak.COLUMNS
    rows = soak.read_segment(path)
    assert rows["env_steps"].tolist() == steps
    assert (rows["segment"] == 1).all()
    assert np.isnan(rows["step_us"][0]) and (rows["step_us"][1:] > 0).all()
    assert (rows["rss_mib"] > 0).all() and (rows["hwm_mib"] >= rows["rss_mib"] - 1e-6).all()
    assert (rows["gc_objects"] > 0).all()
    assert (np.diff(rows["wall_s"]) >= 0).all()
    assert (rows["replay_capacity"] == capacity).all()
    assert rows["replay_size"][0] == 0 and rows["replay_size"][-1] == capacity
    return rows


def _check_summary(soak, name: str, summary, steps: int, capacity: int) -> None:
    assert summary.steps == steps and summary.capacity == capacity
    assert summary.full_at is not None and summary.full_at <= steps
    assert math.isfinite(summary.growth_per_100k)
    assert math.isfinite(summary.step_us_first) and math.isfinite(summary.step_us_last)
    assert summary.rss_start > 0 and summary.rss_end > 0
    line = soak.format_summary(name, summary)
    assert line.startswith(f"SUMMARY {name}:") and "MiB/100k steps" in line


def test_online_soak_writes_rows_plot_and_refuses_a_rerun(soak, tmp_path, one_torch_thread):
    summary = soak.run_soak(
        "online",
        tmp_path,
        steps=300,
        every=100,
        buffer_size=100,
        echo=None,
    )
    rows = _check_rows(soak, tmp_path / "online.csv", [0, 100, 200, 300], capacity=100)
    assert rows["fallbacks"].min() >= 0
    _check_summary(soak, "online", summary, 300, 100)
    assert summary.full_at == 100
    assert (tmp_path / "online.png").stat().st_size > 0

    with pytest.raises(soak.SoakError, match="--new-segment"):
        soak.run_soak("online", tmp_path, steps=100, every=100, echo=None)
    soak.run_soak(
        "online", tmp_path, steps=100, every=100, buffer_size=50, new_segment=True, echo=None
    )
    second = soak.read_segment(tmp_path / "online.csv")
    assert second["segment"].tolist() == [2, 2] and second["env_steps"].tolist() == [0, 100]
    assert len(soak.read_segment(tmp_path / "online.csv", segment=1)["env_steps"]) == 4


def test_vector_soak_counts_env_steps_over_all_sub_envs(soak, tmp_path, one_torch_thread):
    summary = soak.run_soak(
        "vector", tmp_path, steps=400, every=100, buffer_size=200, n_envs=2, echo=None
    )
    rows = _check_rows(soak, tmp_path / "vector.csv", [0, 100, 200, 300, 400], capacity=200)
    assert rows["updates"][-1] == 0  # learning_starts (1000) is past this budget
    _check_summary(soak, "vector", summary, 400, 200)


def test_josepi_soak_records_through_a_learn_callback(soak, tmp_path, one_torch_thread):
    small = {
        "learning_starts": 100,
        "batch_size": 32,
        "policy_kwargs": {"net_arch": [32, 32]},
        "dynamics_hidden_sizes": (32, 32),
    }
    summary = soak.run_soak(
        "josepi",
        tmp_path,
        steps=400,
        every=100,
        buffer_size=150,
        agent_kwargs=small,
        echo=None,
    )
    rows = _check_rows(soak, tmp_path / "josepi.csv", [0, 100, 200, 300, 400], capacity=150)
    assert rows["updates"][-1] > 0  # the dynamics model trained on SAC's buffer
    _check_summary(soak, "josepi", summary, 400, 150)
    assert summary.full_at == 200


def test_summary_fits_growth_after_the_memory_is_full(soak):
    steps = np.arange(0, 21) * 10_000
    rss = np.where(steps < 50_000, 400 + steps / 1e3, 450 + (steps - 50_000) * 2e-5)
    rows = {
        "env_steps": steps,
        "wall_s": steps / 1e3,
        "step_us": np.r_[np.nan, np.full(10, 100.0), np.full(10, 120.0)],
        "rss_mib": rss,
        "hwm_mib": rss,
        "replay_size": np.minimum(steps, 50_000),
        "replay_capacity": np.full(21, 50_000),
        "gc_objects": np.full(21, 10),
        "fallbacks": np.zeros(21, int),
        "updates": steps // 50,
        "load1": np.ones(21),
    }
    summary = soak.summarize(rows)
    assert summary.full_at == 50_000 and summary.rss_full == 450.0
    assert summary.growth_per_100k == pytest.approx(2.0)
    assert summary.step_us_first == pytest.approx(100.0)
    assert summary.step_us_last == pytest.approx(120.0)

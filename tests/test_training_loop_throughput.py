"""benchmarks/training_loop_throughput.py on the smallest sizes: it runs and prints its ratios.

A smoke test only: nothing here is a speed figure, and nothing asserts on one.
"""

from __future__ import annotations

import pytest


@pytest.fixture(scope="module")
def benchmark(benchmark_script):
    return benchmark_script("training_loop_throughput")


def test_sac_cadence_is_one_update_per_four_env_steps(benchmark):
    for n_envs in (1, 2, 4, 8, 12):
        train_freq, gradient_steps = benchmark.sac_cadence(n_envs)
        assert gradient_steps / (train_freq * n_envs) == 1 / 4
    with pytest.raises(ValueError, match="4k envs"):
        benchmark.sac_cadence(3)


def test_quick_run_prints_rounds_medians_and_ratios(benchmark, capsys, tmp_path, one_torch_thread):
    out = tmp_path / "table.md"
    argv = ["--quick", "--tasks", "MuscleFinger", "--layouts", "single", "batched"]
    settings = benchmark.main([*argv, "--num-envs", "2", "--rounds", "1", "--out", str(out)])
    printed = capsys.readouterr().out
    assert [(s.algo, s.layout, s.n_envs) for s in settings] == [
        ("ppo", "single", 1),
        ("ppo", "batched", 2),
        ("sac", "single", 1),
        ("sac", "batched", 2),
    ]
    assert printed.count("round 1/1 MuscleFinger") == 4 and "latent/raw" in printed
    rows = [line for line in printed.splitlines() if line.startswith("| MuscleFinger |")]
    assert len(rows) == 4
    for setting, row in zip(settings, rows, strict=True):
        assert f"| {setting.ratio():.3f} |" in row  # the ratio of the medians is printed
        assert setting.steps[0] > 0 and all(len(r) == 1 for r in setting.rates.values())
    assert (
        "load average" in printed
        and "torch" in printed
        and "training_loop_throughput.py" in printed
    )
    assert out.read_text().strip() == printed[printed.index("## Training-loop") :].strip()

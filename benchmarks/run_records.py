"""One JSON record a trained run, measured once and kept: the loop of the scripts that measure
``jose train`` runs' final policies (``critic_at_policy_states.py``, ``baoding_policies.py``).

A run's checkpoint is git-ignored and the sweep keeps only the last, so a run can be measured
only on the machine that trained it; its record, once written, is what is committed and read
back. Imported by the scripts beside it (``from run_records import measured_runs``).
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from jose_gym.analysis.trained import RunPolicy, load_run_policy
from jose_gym.atomic import atomic_write_text


def add_josepi_run_arguments(parser: argparse.ArgumentParser) -> None:
    """The arguments of the scripts that measure JoSEPi runs against its static control
    (``latent_meaning.py``, ``josepi_own_map_reach.py``): the runs, their task, the shipped model
    whose precoder they act on, the static basis and the stride of the states."""
    parser.add_argument("runs", nargs="+", type=Path, help="trained runs with local checkpoints")
    parser.add_argument("--task", default="KeyTurnFixed", help="the runs' task name")
    parser.add_argument("--dynamics", default="keyturn_rank15", help="the shipped model")
    parser.add_argument("--static-rows", type=Path, required=True, help="JoSEPi's static basis")
    parser.add_argument("--stride", type=int, default=20, help="steps between two states")


def summarise_josepi_runs(
    args: argparse.Namespace,
    script: str,
    measure: Callable[[RunPolicy, argparse.Namespace], dict[str, Any]],
    summary: Callable[[list[dict[str, Any]], str], str],
) -> str:
    """The end of those scripts' ``main``: each run measured once (:func:`measured_runs`), then
    ``summary(records, command)`` written atomically to ``args.out/summary.md``, printed and
    returned (``command``: the line that reran it, ``python benchmarks/<script> ...``)."""
    command = shlex.join(["python", f"benchmarks/{script}", *sys.argv[1:]])
    records = measured_runs(
        args.runs, args.out, lambda policy: measure(policy, args), task=args.task
    )
    text = summary(records, command)
    atomic_write_text(args.out / "summary.md", text)
    print(text)
    return text


def cell_and_seed(run: str) -> tuple[str, int]:
    """``"jose-s10"`` -> ``("jose", 10)``: the sweep's run names, for sorting."""
    cell, seed = run.rsplit("-s", 1)
    return cell, int(seed)


def measured_runs(
    runs: Iterable[Path],
    out: Path,
    measure: Callable[[RunPolicy], dict[str, Any]],
    *,
    task: str | None = None,
) -> list[dict[str, Any]]:
    """Each run's record ``out/<run>.json``, by cell and seed.

    A record already there is read back; otherwise the run's latest checkpoint is loaded
    (:func:`~jose_gym.analysis.trained.load_run_policy`, on the CPU), ``measure(policy)`` gives
    its figures, and ``{"run", "policy", **figures, "seconds"}`` is written atomically. A run
    with neither a record nor a local checkpoint is left out with a line on stderr.

    Args:
        runs: ``jose train`` run directories.
        out: Folder of the records (created).
        measure: The figures of one loaded run.
        task: The analysed body's task, checked against each run's (``None``: no check).

    Returns:
        The records, sorted by cell, then seed.
    """
    out.mkdir(parents=True, exist_ok=True)
    records = []
    for run in runs:
        run = Path(run).resolve()
        path = out / f"{run.name}.json"
        if not path.exists():
            if not (run / "checkpoint").is_dir():
                print(f"{run.name}: no record and no local checkpoint, left out", file=sys.stderr)
                continue
            start = time.perf_counter()
            with load_run_policy(run, task, device="cpu") as policy:
                record = {"run": run.name, "policy": policy.description, **measure(policy)}
            record["seconds"] = time.perf_counter() - start
            atomic_write_text(path, json.dumps(record, indent=2) + "\n")
            print(f"{run.name}: measured in {record['seconds']:.0f} s")
        records.append(json.loads(path.read_text()))
    return sorted(records, key=lambda record: cell_and_seed(record["run"]))

"""Crash safety measured: ``jose train`` killed with SIGKILL at random moments, resumed, compared.

For each algorithm, an uninterrupted *twin* run of ``jose train`` on MuscleFinger (a small
budget) is trained first. Then *victim* runs of the same command are killed with ``SIGKILL``
at random moments (seeded) and continued each time: with ``jose train --resume`` when a
checkpoint folder exists, else with the first command again (a run killed before its first
checkpoint starts over, as ``jose train`` documents). A victim runs until it finishes; new
victims are started until ``--kills`` kills are spent. Each finished victim is compared with
the twin: ``evaluations.csv`` and ``episodes.csv`` byte for byte, and in the final checkpoint
the replay (PPO: rollout) buffer's arrays, every tensor of the agent's ``.pth`` files
(networks, optimisers, entropy coefficient), the normaliser's statistics and the whole run
state (random states, episode snapshots, counters); for JoSEPi also every dynamics snapshot's
weights. These are what tests/test_training.py's resume tests compare, and more.

Three kinds of kill moment are drawn, per attempt:

| kind | share | when |
|---|---|---|
| ``write`` | 40 % | while a checkpoint is written: 0 to 30 ms after the attempt's n-th (1-4) |
| | | staging folder ``.checkpoint-*.tmp`` appears |
| ``early`` | 15 % | 0.3 s to the twin's first-checkpoint time after launch (mostly before |
| | | the first checkpoint, or while a resume loads) |
| ``random`` | 45 % | 0.3 s to the attempt's expected end after launch (the twin's time to |
| | | its first step, plus its training time times the share of steps left) |

After every kill, the run directory is audited before anything touches it: every file of
``checkpoint/`` (and ``checkpoint.old/``) against its manifest's SHA-256
(:func:`jose_gym.experiments.checkpoint.verify_checkpoint`, ``synergies.npz`` included),
``run.json`` read back, each CSV parsed (:func:`~jose_gym.experiments.run_directory.read_csv`;
a last line cut short by the kill is counted apart: the resume drops it), each dynamics
snapshot loaded with its checksum. The steps a kill loses are the env steps the run had reached
(an observer in the victim process records the step count at every env step) less the step of
the checkpoint it continues from, against the checkpoint interval: ``--checkpoint-freq`` for
the off-policy agents (one env step a rollout), and PPO's rollout of 2048 steps (its
checkpoints come at rollout ends).

The victims run ``jose_gym.cli.main`` (what the ``jose`` command runs) in a child process of
this script (``--observe``), whose only addition is the step observer; the twin is the plain
``python -m jose_gym.cli``.

Usage:
    .venv/bin/python benchmarks/kill_resume.py                    # every algorithm, 20 kills each
    .venv/bin/python benchmarks/kill_resume.py --algos sac --kills 5 --jobs 1

Writes ``benchmarks/results/kill_resume/kill_resume.{md,json}`` (``--out``): the table, the
settings, and every kill.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import os
import pickle
import platform
import random
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import zipfile
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from machine_info import cpu_model  # the helper beside this script

ROOT = Path(__file__).resolve().parents[1]
ALGOS = ("josepi", "sac", "td3", "ppo", "sar", "sdsar", "lattice")
OFF_POLICY = frozenset({"josepi", "sac", "td3", "sar", "sdsar", "lattice"})
PPO_ROLLOUT = 2048  # Stable-Baselines3's n_steps (jose train keeps PPO's defaults)
KINDS = (("write", 0.4), ("early", 0.15), ("random", 0.45))
POLL_S = 0.001
MAX_ATTEMPTS = 80
STAGING_PREFIX, STAGING_SUFFIX = ".checkpoint-", ".tmp"


# --------------------------------------------------------------------------- the command


@dataclass(frozen=True)
class Budget:
    """The small training budget of every run (twin and victims)."""

    steps: int = 1500
    checkpoint_freq: int = 250
    eval_freq: int = 500
    eval_episodes: int = 2
    seed: int = 0
    learning_starts: int = 200
    batch_size: int = 64
    hidden: str = "64,64"


def run_steps(algo: str, budget: Budget) -> int:
    """The env steps of a run of ``algo`` (PPO: at least its two rollouts)."""
    return max(budget.steps, 2 * PPO_ROLLOUT) if algo == "ppo" else budget.steps


def train_argv(algo: str, out: Path, budget: Budget) -> list[str]:
    """``jose train`` arguments (without ``jose``) of a run of ``algo`` into ``out``."""
    steps = run_steps(algo, budget)
    argv = [
        "train",
        "MuscleFinger",
        "--algo",
        algo,
        "--steps",
        str(steps),
        "--seed",
        str(budget.seed),
        "--checkpoint-freq",
        str(budget.checkpoint_freq),
        "--eval-freq",
        str(budget.eval_freq),
        "--eval-episodes",
        str(budget.eval_episodes),
        "--batch-size",
        str(budget.batch_size),
        "--hidden",
        budget.hidden,
        "--no-progress",
        "--out",
        str(out),
    ]
    if algo in OFF_POLICY:
        argv += ["--learning-starts", str(budget.learning_starts)]
    if algo == "josepi":
        argv += ["--dynamics-hidden", budget.hidden]
    if algo in ("sar", "sdsar"):
        argv += ["--play-steps", "1000", "--synergies", "3", "--sdsar-steps", "100"]
    return argv


def checkpoint_interval(algo: str, budget: Budget) -> int:
    """Env steps between two checkpoints (module docs)."""
    if algo == "ppo":
        return math.ceil(budget.checkpoint_freq / PPO_ROLLOUT) * PPO_ROLLOUT
    return budget.checkpoint_freq


def _observe(step_file: str, argv: Sequence[str]) -> int:
    """Run ``jose`` with ``argv``, writing the env step count to ``step_file`` at every step
    and creating ``step_file.learning`` once the run is built or loaded and starts to learn."""
    from jose_gym.cli import main
    from jose_gym.experiments import session as session_module

    handle = os.open(step_file, os.O_RDWR | os.O_CREAT, 0o644)
    on_step, learn = session_module.SessionCallback._on_step, session_module.TrainingSession.learn

    def observed(self) -> bool:
        os.pwrite(handle, b"%12d\n" % self.num_timesteps, 0)
        return on_step(self)

    def learning(self) -> None:
        Path(f"{step_file}.learning").touch()
        learn(self)

    session_module.SessionCallback._on_step = observed
    session_module.TrainingSession.learn = learning
    return main(list(argv))


def read_steps(step_file: Path) -> int | None:
    """The last step count a victim's observer wrote (``None``: it has not stepped yet)."""
    try:
        text = step_file.read_bytes()[:13].strip()
    except OSError:
        return None
    return int(text) if text.isdigit() else None


def _child_env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
    env.setdefault("MUJOCO_GL", "egl")
    return env


def launch(argv: Sequence[str], log: Path, step_file: Path | None) -> subprocess.Popen:
    """Start ``jose`` (observed when ``step_file`` is given) with its output in ``log``."""
    if step_file is None:
        command = [sys.executable, "-m", "jose_gym.cli", *argv]
    else:
        command = [sys.executable, str(Path(__file__).resolve()), "--observe", str(step_file)]
        command += ["--", *argv]
    with open(log, "ab") as output:
        return subprocess.Popen(command, stdout=output, stderr=subprocess.STDOUT, env=_child_env())


# --------------------------------------------------------------------------- audit


def staging_folders(run_dir: Path) -> list[str]:
    """Names of the checkpoint writer's staging folders in ``run_dir``."""
    try:
        names = os.listdir(run_dir)
    except OSError:
        return []
    return sorted(n for n in names if n.startswith(STAGING_PREFIX) and n.endswith(STAGING_SUFFIX))


@dataclass
class Audit:
    """What a run directory holds right after a kill (or at the end)."""

    problems: list[str] = field(default_factory=list)
    """Half-written or unreadable files: any entry is a failure."""
    cut_lines: list[str] = field(default_factory=list)
    """CSV files whose last line the kill cut short (the resume drops it)."""
    checkpoint_step: int | None = None
    """The step of the checkpoint a resume continues from (``None``: none)."""
    staging: int = 0
    old_checkpoint: bool = False
    files_verified: int = 0


def audit(run_dir: Path, algo: str) -> Audit:
    """Check every file of ``run_dir`` (module docs)."""
    from jose_gym.dynamics import load_dynamics
    from jose_gym.experiments import checkpoint as ckpt
    from jose_gym.experiments.run import read_spec
    from jose_gym.experiments.run_directory import (
        EPISODE_COLUMNS,
        EVALUATION_COLUMNS,
        MANIFEST_FILE,
        RUN_FILE,
        SYNERGIES_FILE,
        dynamics_snapshots,
        read_csv,
    )

    result = Audit(staging=len(staging_folders(run_dir)))
    result.old_checkpoint = (run_dir / "checkpoint.old").exists()
    if not run_dir.exists():
        return result
    run_id = None
    if (run_dir / RUN_FILE).exists():
        try:
            read_spec(run_dir)
            run_id = json.loads((run_dir / RUN_FILE).read_text()).get("run_id")
            result.files_verified += 1
        except Exception as error:  # any failure is a finding
            result.problems.append(f"{RUN_FILE}: {error}")
    run_files = [SYNERGIES_FILE] if algo in ("sar", "sdsar") else []
    for name in ("checkpoint", "checkpoint.old"):
        folder = run_dir / name
        if not folder.is_dir():
            continue
        try:
            ckpt.verify_checkpoint(folder, ckpt.RESUME_FILES, run_id=run_id, run_files=run_files)
            manifest = json.loads((folder / MANIFEST_FILE).read_text())
            result.files_verified += len(manifest["files"]) + len(run_files) + 1
        except Exception as error:
            result.problems.append(f"{name}/: {error}")
    try:
        folder = ckpt.checkpoint_path(run_dir, ckpt.RESUME_FILES)
        manifest = json.loads((folder / MANIFEST_FILE).read_text())
        result.checkpoint_step = int(manifest["timesteps"])
    except ckpt.NoCheckpointError:
        result.checkpoint_step = None
    except Exception as error:
        result.problems.append(f"checkpoint: {error}")
    for name, columns in (
        ("evaluations.csv", EVALUATION_COLUMNS),
        ("episodes.csv", EPISODE_COLUMNS),
    ):
        path = run_dir / name
        if not path.exists():
            continue
        data = path.read_bytes()
        if data and not data.endswith(b"\n"):
            result.cut_lines.append(name)
        try:
            read_csv(path, columns)
            result.files_verified += 1
        except Exception as error:
            result.problems.append(f"{name}: {error}")
    for step, path in dynamics_snapshots(run_dir):
        try:
            load_dynamics(path)
            result.files_verified += 1
        except Exception as error:
            result.problems.append(f"dynamics snapshot {step}: {error}")
    return result


# --------------------------------------------------------------------------- comparison


def _equal(a: Any, b: Any) -> bool:
    """Deep equality of checkpoint contents: tensors, arrays (NaN equal to NaN), containers."""
    import numpy as np
    import torch

    if isinstance(a, torch.Tensor) or isinstance(b, torch.Tensor):
        return (
            isinstance(a, torch.Tensor)
            and isinstance(b, torch.Tensor)
            and a.shape == b.shape
            and a.dtype == b.dtype
            and bool(torch.equal(a.nan_to_num(), b.nan_to_num()))
        )
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.array_equal(
            np.asarray(a), np.asarray(b), equal_nan=np.asarray(a).dtype.kind == "f"
        )
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_equal(a[k], b[k]) for k in a)
    if isinstance(a, list | tuple) and isinstance(b, list | tuple):
        return len(a) == len(b) and all(_equal(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return type(a) is type(b) and a == b


def _pth(path: Path) -> dict[str, Any]:
    import torch

    with zipfile.ZipFile(path) as archive:
        return {
            name: torch.load(io.BytesIO(archive.read(name)), map_location="cpu", weights_only=False)
            for name in archive.namelist()
            if name.endswith(".pth")
        }


def _replay(path: Path) -> dict[str, Any]:
    import numpy as np

    with np.load(path) as data:
        return {name: data[name] for name in data.files}


def _normaliser(path: Path) -> dict[str, Any]:
    with open(path, "rb") as file:
        normaliser = pickle.load(file)

    def moments(rms: Any) -> Any:
        if isinstance(rms, dict):  # a dict observation space: one per key
            return {key: moments(value) for key, value in rms.items()}
        return (rms.mean, rms.var, rms.count)

    # vars(): a VecNormalize without its venv sends a missing attribute's lookup round forever
    return {name: moments(vars(normaliser)[name]) for name in ("obs_rms", "ret_rms")}


def _state(path: Path) -> dict[str, Any]:
    with open(path, "rb") as file:
        return pickle.load(file)


def _snapshots(run_dir: Path) -> dict[int, Any]:
    from jose_gym.dynamics import load_dynamics
    from jose_gym.experiments.run_directory import dynamics_snapshots

    return {step: load_dynamics(path).state_dict() for step, path in dynamics_snapshots(run_dir)}


COMPARED: dict[str, Callable[[Path], Any]] = {
    "checkpoint/replay.npz": _replay,
    "checkpoint/agent.zip": _pth,
    "checkpoint/vecnormalize.pkl": _normaliser,
    "checkpoint/state.pkl": _state,
}


def compare(twin: Path, victim: Path) -> list[str]:
    """What differs between a finished victim and its twin (empty: nothing)."""
    differences = []

    def content(path: Path) -> bytes | None:
        return path.read_bytes() if path.exists() else None

    for name in ("evaluations.csv", "episodes.csv"):
        if content(twin / name) != content(victim / name):
            differences.append(name)
    for name, load in COMPARED.items():
        try:
            if not _equal(load(twin / name), load(victim / name)):
                differences.append(name)
        except Exception as error:
            differences.append(f"{name} ({error})")
    if not _equal(_snapshots(twin), _snapshots(victim)):
        differences.append("dynamics_snapshots/")
    return differences


# --------------------------------------------------------------------------- one algorithm


@dataclass
class Timeline:
    """When the twin reached its milestones, in seconds after launch."""

    learning: float
    """``run.json`` written: the envs and agent built (synergies fitted), training begins."""
    first_checkpoint: float
    total: float

    def attempt(self, fraction_left: float) -> float:
        """The expected duration of an attempt with ``fraction_left`` of the steps to go."""
        return self.learning + fraction_left * (self.total - self.learning)


@dataclass
class Kill:
    """One SIGKILL and what it left."""

    algo: str
    victim: int
    attempt: int
    mode: str
    kind: str
    seconds: float
    steps_at_kill: int
    during_write: bool
    resumes_from: int
    steps_lost: int
    problems: list[str]
    cut_lines: list[str]
    staging_left: int
    files_verified: int


@dataclass
class Victim:
    """One victim run: its attempts, and how it ended."""

    index: int
    attempts: list[dict[str, Any]] = field(default_factory=list)
    finished: bool = False
    failure: str | None = None
    differences: list[str] | None = None
    final_problems: list[str] = field(default_factory=list)
    staging_at_end: int = 0


def _twin(algo: str, work: Path, budget: Budget) -> tuple[Path, Timeline]:
    """Train the uninterrupted twin, noting when its first checkpoint appeared."""
    out = work / "twin"
    start = time.monotonic()
    process = launch(train_argv(algo, out, budget), work / "twin.log", None)
    learning = first = None
    while process.poll() is None:
        if learning is None and (out / "run.json").exists():
            learning = time.monotonic() - start
        if first is None and (out / "checkpoint").exists():
            first = time.monotonic() - start
        time.sleep(0.01)
    total = time.monotonic() - start
    if process.returncode != 0:
        log = (work / "twin.log").read_text(errors="replace")[-2000:]
        raise RuntimeError(f"the {algo} twin failed ({process.returncode}):\n{log}")
    first = first or total
    return out, Timeline(learning=learning or first, first_checkpoint=first, total=total)


def _plan(
    rng: random.Random, timeline: Timeline, fraction_left: float
) -> tuple[str, float | int, float]:
    """A kill moment: (kind, seconds after launch or the n-th staging folder, delay), for an
    attempt with ``fraction_left`` of the run's steps to go."""
    kind = rng.choices([k for k, _ in KINDS], weights=[w for _, w in KINDS])[0]
    if kind == "write":
        return kind, rng.randint(1, 4), rng.uniform(0.0, 0.03)
    end = timeline.first_checkpoint if kind == "early" else timeline.attempt(fraction_left)
    return kind, rng.uniform(0.3, max(0.31, end)), 0.0


def wait_and_kill(
    process: subprocess.Popen,
    run_dir: Path,
    kind: str,
    when: float | int,
    delay: float = 0.0,
    step_file: Path | None = None,
) -> tuple[bool, float]:
    """Wait for the planned moment and SIGKILL ``process``; (killed, seconds after launch).

    ``kind``: ``"write"`` (the ``when``-th new staging folder, then ``delay`` seconds),
    ``"step"`` (the observer's step count in ``step_file`` at ``when`` or past it), any
    other: ``when`` seconds after the call. ``(False, ...)``: the process ended first.
    """
    start = time.monotonic()
    stale = set(staging_folders(run_dir))
    seen: set[str] = set()
    while process.poll() is None:
        elapsed = time.monotonic() - start
        if kind == "write":
            seen.update(set(staging_folders(run_dir)) - stale)
            if len(seen) >= when:
                time.sleep(delay)
                break
        elif kind == "step":
            if step_file is not None and (read_steps(step_file) or 0) >= when:
                break
        elif elapsed >= when:
            break
        time.sleep(POLL_S)
    if process.poll() is not None:
        return False, time.monotonic() - start
    process.send_signal(signal.SIGKILL)
    process.wait()
    return True, time.monotonic() - start


def run_algorithm(
    algo: str, budget: Budget, kills: int, work: Path, seed: int, say: Callable[[str], None]
) -> dict[str, Any]:
    """Twin, victims and kills of one algorithm; returns its summary and records."""
    from jose_gym.experiments.run import stopped_before_checkpoint

    work.mkdir(parents=True, exist_ok=True)
    rng = random.Random(f"{seed}-{algo}")
    started = time.monotonic()
    twin, timeline = _twin(algo, work, budget)
    first = timeline.first_checkpoint
    say(f"{algo}: twin {timeline.total:.1f} s (first checkpoint at {first:.1f} s)")
    records: list[Kill] = []
    victims: list[Victim] = []
    while len(records) < kills:
        victim = Victim(index=len(victims))
        victims.append(victim)
        run_dir = work / f"victim-{victim.index}"
        progress = 0  # the highest env step this victim has reached since its last checkpoint
        for attempt in range(MAX_ATTEMPTS):
            resume = run_dir.exists() and not stopped_before_checkpoint(run_dir)
            resume = resume and (run_dir / "run.json").exists()
            if resume:
                argv = ["train", "--resume", "--out", str(run_dir), "--no-progress"]
                mode = "resume"
            else:
                argv = train_argv(algo, run_dir, budget)
                mode = "restart" if attempt else "start"
            start_step = (audit(run_dir, algo).checkpoint_step or 0) if resume else 0
            progress = max(progress, start_step) if resume else 0
            step_file = work / f"steps-{victim.index}-{attempt}"
            stale = set(staging_folders(run_dir))  # left by an earlier kill
            process = launch(argv, work / f"victim-{victim.index}.log", step_file)
            planned = len(records) < kills
            left = 1.0 - start_step / run_steps(algo, budget)
            kind, when, delay = _plan(rng, timeline, left) if planned else ("none", math.inf, 0.0)
            killed, seconds = wait_and_kill(process, run_dir, kind, when, delay)
            observed = read_steps(step_file)
            learning = Path(f"{step_file}.learning")
            loaded = learning.exists()
            step_file.unlink(missing_ok=True)
            learning.unlink(missing_ok=True)
            entry = {"mode": mode, "kind": kind, "seconds": round(seconds, 3), "killed": killed}
            entry["returncode"] = process.returncode
            entry["from_step"] = start_step
            entry["reached_step"] = observed
            entry["learning"] = loaded
            victim.attempts.append(entry)
            if not killed:
                if process.returncode != 0:
                    log = (work / f"victim-{victim.index}.log").read_text(errors="replace")
                    victim.failure = f"{mode} exited {process.returncode}: {log[-1500:]}"
                    say(f"{algo}: victim {victim.index} {mode} FAILED ({process.returncode})")
                else:
                    victim.finished = True
                break
            if observed is not None:
                progress = max(progress, observed)
            state = audit(run_dir, algo)
            resumes_from = state.checkpoint_step or 0
            lost = max(0, progress - resumes_from)
            record = Kill(
                algo=algo,
                victim=victim.index,
                attempt=attempt,
                mode=mode,
                kind=kind,
                seconds=round(seconds, 3),
                steps_at_kill=progress,
                during_write=bool(set(staging_folders(run_dir)) - stale or state.old_checkpoint),
                resumes_from=resumes_from,
                steps_lost=lost,
                problems=state.problems,
                cut_lines=state.cut_lines,
                staging_left=state.staging,
                files_verified=state.files_verified,
            )
            records.append(record)
            progress = resumes_from
            say(
                f"{algo}: kill {len(records)}/{kills} ({kind}, {mode}) at {seconds:.2f} s, "
                f"step {record.steps_at_kill} -> resumes from {resumes_from}"
                f"{' during a checkpoint write' if record.during_write else ''}"
                f"{'; PROBLEMS: ' + '; '.join(state.problems) if state.problems else ''}"
            )
        else:
            victim.failure = f"not finished after {MAX_ATTEMPTS} attempts"
        if victim.finished:
            victim.differences = compare(twin, run_dir)
            end = audit(run_dir, algo)
            victim.final_problems = end.problems
            victim.staging_at_end = end.staging + int(end.old_checkpoint)
            verdict = (
                "equal to the twin" if not victim.differences else f"DIFFERS: {victim.differences}"
            )
            attempts = len(victim.attempts)
            say(f"{algo}: victim {victim.index} finished after {attempts} attempts, {verdict}")
        if victim.failure is not None:
            break  # investigate instead of killing on
    return _summary(algo, budget, records, victims, time.monotonic() - started, timeline)


def _summary(
    algo: str,
    budget: Budget,
    records: list[Kill],
    victims: list[Victim],
    seconds: float,
    timeline: Timeline,
) -> dict[str, Any]:
    attempts = [a for v in victims for a in v.attempts]
    resumes = [a for a in attempts if a["mode"] == "resume"]
    # a resume succeeded when it finished, or was killed after it had loaded and begun to learn
    resumed_ok = [
        a
        for a in resumes
        if (not a["killed"] and a["returncode"] == 0) or (a["killed"] and a["learning"])
    ]
    resume_failed = [a for a in resumes if not a["killed"] and a["returncode"] != 0]
    interval = checkpoint_interval(algo, budget)
    lost = [r.steps_lost for r in records]
    finished = [v for v in victims if v.finished]
    return {
        "algo": algo,
        "kills": len(records),
        "kills_during_write": sum(r.during_write for r in records),
        "kills_before_first_checkpoint": sum(r.resumes_from == 0 for r in records),
        "resumes": len(resumes),
        "resumes_succeeded": len(resumed_ok),
        "resumes_killed_while_loading": len(resumes) - len(resumed_ok) - len(resume_failed),
        "resumes_failed": len(resume_failed),
        "restarts": sum(a["mode"] == "restart" for a in attempts),
        "victims": len(victims),
        "victims_finished": len(finished),
        "victims_equal": sum(v.differences == [] for v in finished),
        "steps_lost_mean": round(sum(lost) / len(lost), 1) if lost else 0.0,
        "steps_lost_max": max(lost, default=0),
        "checkpoint_interval": interval,
        "max_lost_over_interval": round(max(lost, default=0) / interval, 3),
        "half_written_files": sum(len(r.problems) for r in records)
        + sum(len(v.final_problems) for v in victims),
        "files_verified": sum(r.files_verified for r in records),
        "csv_lines_cut": sum(len(r.cut_lines) for r in records),
        "staging_after_kill": sum(r.staging_left > 0 for r in records),
        "staging_left_at_end": sum(v.staging_at_end for v in victims),
        "twin_seconds": round(timeline.total, 1),
        "seconds": round(seconds, 1),
        "failures": [v.failure for v in victims if v.failure],
        "differences": [v.differences for v in finished if v.differences],
        "kill_records": [asdict(r) for r in records],
        "victim_records": [asdict(v) for v in victims],
    }


def _failed(algo: str, budget: Budget, error: str) -> dict[str, Any]:
    """The summary of an algorithm whose twin could not be trained."""
    summary = _summary(algo, budget, [], [], 0.0, Timeline(0.0, 0.0, 0.0))
    summary["failures"] = [error]
    return summary


# --------------------------------------------------------------------------- report

COLUMNS = (
    ("algo", "algorithm"),
    ("kills", "kills"),
    ("kills_during_write", "during a checkpoint write"),
    ("kills_before_first_checkpoint", "before the first checkpoint"),
    ("resumes_succeeded", "resumes succeeded"),
    ("resumes_killed_while_loading", "resumes killed while loading"),
    ("resumes_failed", "resumes failed"),
    ("restarts", "restarts"),
    ("victims_equal", "runs equal to the twin"),
    ("steps_lost_mean", "steps lost per kill: mean"),
    ("steps_lost_max", "max"),
    ("checkpoint_interval", "checkpoint interval"),
    ("files_verified", "files checked after the kills"),
    ("half_written_files", "half-written files"),
    ("staging_left_at_end", "staging folders left"),
)


def table(summaries: Sequence[dict[str, Any]]) -> str:
    """The Markdown table of the summaries."""
    rows = ["| " + " | ".join(title for _, title in COLUMNS) + " |"]
    rows.append("|" + "|".join("---" if k == "algo" else "---:" for k, _ in COLUMNS) + "|")
    for summary in summaries:
        cells = []
        for key, _ in COLUMNS:
            value = summary[key]
            if key == "resumes_succeeded":
                value = f"{value}/{summary['resumes']}"
            elif key == "victims_equal":
                value = f"{value}/{summary['victims_finished']}"
            cells.append(str(value))
        rows.append("| " + " | ".join(cells) + " |")
    return "\n".join(rows)


def machine() -> str:
    """The machine, in words."""
    system = f"{platform.system()} {platform.release()}"
    return f"{cpu_model()}, {os.cpu_count()} cores, {system}, Python {platform.python_version()}"


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--algos", nargs="+", choices=ALGOS, default=list(ALGOS))
    parser.add_argument("--kills", type=int, default=20, help="kills per algorithm")
    parser.add_argument("--jobs", type=int, default=2, help="algorithms run at a time")
    parser.add_argument("--seed", type=int, default=0, help="seed of the kill moments")
    parser.add_argument("--steps", type=int, default=Budget.steps)
    parser.add_argument("--checkpoint-freq", type=int, default=Budget.checkpoint_freq)
    parser.add_argument("--eval-freq", type=int, default=Budget.eval_freq)
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/kill_resume")
    parser.add_argument("--work", type=Path, default=None, help="run folders (default: temp)")
    parser.add_argument("--keep", action="store_true", help="keep the run folders")
    parser.add_argument(
        "--report", action="store_true", help="only rewrite --out's Markdown from its JSON"
    )
    args = parser.parse_args(argv)
    if args.report:
        data = json.loads((args.out / "kill_resume.json").read_text())
        write_report(args.out, data["settings"], data["algorithms"])
        return 0
    budget = Budget(
        steps=args.steps, checkpoint_freq=args.checkpoint_freq, eval_freq=args.eval_freq
    )
    work = args.work or Path(tempfile.mkdtemp(prefix="kill_resume-"))
    lock = threading.Lock()

    def say(line: str) -> None:
        with lock:
            print(line, flush=True)

    command = shlex_join([sys.executable, *sys.argv]) if argv is None else None
    started = time.strftime("%Y-%m-%d %H:%M:%S %Z")
    begin = time.monotonic()
    try:
        with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
            futures = [
                pool.submit(run_algorithm, algo, budget, args.kills, work / algo, args.seed, say)
                for algo in args.algos
            ]
            summaries = []
            for algo, future in zip(args.algos, futures, strict=True):
                try:
                    summaries.append(future.result())
                except Exception as error:  # the twin failed: report it, keep the others
                    say(f"{algo}: FAILED: {error}")
                    summaries.append(_failed(algo, budget, str(error)))
    finally:
        if not args.keep and args.work is None:
            shutil.rmtree(work, ignore_errors=True)
    print("\n" + table(summaries))
    settings = {
        "command": command,
        "date": started,
        "machine": machine(),
        "load_average_at_start": os.getloadavg(),
        "budget": asdict(budget),
        "kills": args.kills,
        "jobs": args.jobs,
        "seed": args.seed,
        "wall_seconds": round(time.monotonic() - begin, 1),
        "example_command": shlex_join(["jose", *train_argv("sac", Path("RUN"), budget)]),
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "kill_resume.json").write_text(
        json.dumps({"settings": settings, "algorithms": summaries}, indent=2) + "\n"
    )
    write_report(args.out, settings, summaries)
    failed = any(s["failures"] or s["differences"] or s["half_written_files"] for s in summaries)
    return 1 if failed else 0


def write_report(out: Path, settings: dict[str, Any], summaries: Sequence[dict]) -> None:
    """Write ``out/kill_resume.md``: the settings and :func:`table`."""
    (out / "kill_resume.md").write_text(
        "# jose train killed with SIGKILL and resumed\n\n"
        f"Command: `{settings['command']}`\n\nDate: {settings['date']}; machine: "
        f"{settings['machine']}; {settings['wall_seconds']} s.\n\nEach run: "
        f"`{settings['example_command']}` (PPO: 4096 steps, its two rollouts; SAR/SD-SAR: "
        "--play-steps 1000 --synergies 3 --sdsar-steps 100; JoSEPi: --dynamics-hidden "
        "64,64).\n\n"
        "A resume *succeeded* when it finished or, killed, had loaded the checkpoint and "
        "begun to learn; one *killed while loading* was killed before (no verdict); one "
        "*failed* exited non-zero by itself. Steps lost: the env steps reached less the step "
        "of the checkpoint continued from (PPO checkpoints at its 2048-step rollout ends). "
        "Files checked: after every kill, every checkpoint file against the manifest's "
        "SHA-256, run.json, both CSVs and the dynamics snapshots, each read back.\n\n"
        f"{table(summaries)}\n"
    )


def shlex_join(parts: Sequence[str]) -> str:
    return shlex.join(str(part) for part in parts)


if __name__ == "__main__":
    if len(sys.argv) > 2 and sys.argv[1] == "--observe":
        separator = sys.argv.index("--")
        sys.exit(_observe(sys.argv[2], sys.argv[separator + 1 :]))
    with contextlib.suppress(KeyboardInterrupt):
        sys.exit(main())
    sys.exit(130)

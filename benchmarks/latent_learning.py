"""The learning proof at CPU scale: one unmodified SB3 algorithm on four action spaces.

Trains the same Stable-Baselines3 algorithm (SAC by default, PPO on request), with the same
budget and settings, on one task four ways:

- ``raw``: the raw muscles (``JoSE-<Task>-Muscles-v0``, or a MyoSuite id as it is);
- ``jose``: the JoSE latent env on a pretrained manifold, frozen
  (``gymnasium.make("JoSE-<Task>-v0", dynamics=CKPT, learn=False)``; ``--thompson`` sets the
  MC-dropout sampling while training, evaluation uses the deterministic manifold);
- ``static``: a static subspace of the same ``k`` through the same map
  (:class:`jose_gym.baselines.static_subspace.StaticSubspaceActionWrapper`): the top-``k``
  principal directions of the play commands the manifold was fitted on (``--static-basis pca``)
  or the Fréchet mean of the manifold over the play states (``--static-basis frechet``);
- ``sar``: SAR (:class:`jose_gym.baselines.SARActionWrapper`, synergies fitted on the same play
  data, as ``jose train --algo sar`` does).

Each (variant, seed) run goes into ``ROOT/<task>/<variant>-s<seed>/``: ``settings.json`` at the
start, ``evaluations.csv`` (one row per evaluation, written as it happens) and ``result.json``
when it is complete; a complete run is skipped when the driver runs again (resumable at run
granularity; an incomplete run starts over). Evaluation: ``--eval-episodes`` deterministic
episodes on fixed seeds (the same for every variant), observations normalised with the
training statistics; fraction solved = solved steps / maximum episode length (the paper's);
the rows also carry statistics of the unit muscle commands sent (saturation, mean |u|,
effective dimension) and the policy's entropy coefficient and action spread.

Then it aggregates the complete runs: IQM with 95 % stratified-bootstrap confidence intervals
(``jose_gym.experiments.statistics``: rliable's, or the same percentile bootstrap in numpy where
rliable's cannot run; rliable 1.2.0 declares ``arch < 8``, and arch 7.x does not import with
pandas 3, so ``make test`` installs rliable 1.2.0 and arch 8.0.0 from requirements/sweep.txt
with ``--no-deps``, which that module adapts to) and mean ± s.e.m. of the final fraction solved
and return, into ``ROOT/<task>/summary.md``, and learning
curves (mean ± s.e.m. over seeds) into ``ROOT/<task>/learning_curves.png``.

The defaults are the measured matrix (``runs/latent_learning/myoHandReachFixed-v0``): SB3 SAC,
[256, 256], 25k steps, one update every 4 env steps, evaluation every 1000 steps on one
episode (``myoHandReachFixed-v0`` resets deterministically: ten seeds gave ten identical
episodes), on the manifold ``jose pretrain`` fitted to 60k pink-noise play of the task::

    nice -n 5 .venv/bin/python benchmarks/latent_learning.py               # resumes / skips
    nice -n 5 .venv/bin/python benchmarks/latent_learning.py --variants jose-off static-frechet
    nice -n 5 .venv/bin/python benchmarks/latent_learning.py --diagnose 20  # no training
    .venv/bin/python benchmarks/latent_learning.py --aggregate-only
    .venv/bin/python benchmarks/latent_learning.py --quick                  # smoke test, < 2 min
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import os
import shlex
import shutil
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent / "runs" / "latent_learning"
CACHE = Path(
    os.environ.get("JOSE_LEARNING_CACHE", Path.home() / ".cache" / "jose_gym" / "latent_learning")
)
"""Play data and fitted models (large: not committed); set ``JOSE_LEARNING_CACHE`` to move it
(the user cache directory by default, as ``benchmarks/manifold_physics.py``'s)."""
VARIANTS = ("raw", "jose", "static", "sar")
EXTRA_VARIANTS = ("jose-off", "static-frechet")
"""``jose-off``: the JoSE env with ``thompson="off"`` while training too; ``static-frechet``:
the static variant on the Fréchet mean of the manifold over the play states."""
EVAL_SEED = 10_000
SATURATION = 0.95
LATE = 5
EVAL_COLUMNS = (
    "timesteps",
    "wall_s",
    "return_mean",
    "return_sem",
    "solved_mean",
    "solved_sem",
    "length_mean",
    "distance",
    "saturated",
    "abs_command",
    "command_dims",
    "ent_coef",
    "action_std",
)


# --------------------------------------------------------------------------- settings


@dataclasses.dataclass(frozen=True)
class RunSettings:
    """Everything that defines one run (written to ``settings.json``; compared on resume)."""

    task: str
    variant: str
    seed: int
    algo: str
    steps: int
    eval_freq: int
    eval_episodes: int
    net_arch: tuple[int, ...]
    learning_rate: float
    batch_size: int
    gamma: float
    # SAC
    buffer_size: int
    learning_starts: int
    train_freq: int
    gradient_steps: int
    tau: float
    # PPO
    n_envs: int
    n_steps: int
    n_epochs: int
    # latent variants
    rank: int
    dynamics: str | None
    thompson: str
    static_basis: str
    play: str | None
    n_synergies: int

    def to_json(self) -> dict[str, Any]:
        data = dataclasses.asdict(self)
        data["net_arch"] = list(self.net_arch)
        return data


def _variant_settings(base: dict[str, Any], variant: str) -> dict[str, Any]:
    """Drop the settings a variant does not use, so that its runs are compared on what counts."""
    settings = dict(base, variant=variant)
    if variant == "jose-off":
        settings["thompson"] = "off"
    if variant == "static-frechet":
        settings["static_basis"] = "frechet"
    if not variant.startswith("jose"):
        settings["thompson"] = "n/a"
        if variant != "static-frechet":  # its basis comes from the manifold
            settings["dynamics"] = None
    if not variant.startswith("static"):
        settings["static_basis"] = "n/a"
    if variant != "sar":
        settings["n_synergies"] = 0
    if variant not in ("static", "static-frechet", "sar"):
        settings["play"] = None
    if variant == "raw":
        settings["rank"] = 0
    if variant == "sar":
        settings["rank"] = 0
    return settings


# --------------------------------------------------------------------------- tasks and envs


def _register() -> None:
    import myosuite  # noqa: F401  (MyoSuite's ids)

    import jose_gym  # noqa: F401  (the JoSE ids)


def _is_jose_task(task: str) -> bool:
    from jose_gym.envs.registration import task_names

    return task in task_names()


def raw_id(task: str) -> str:
    """The raw muscle id of a JoSE task name, or the id itself."""
    return f"JoSE-{task}-Muscles-v0" if _is_jose_task(task) else task


def _slug(task: str) -> str:
    return task.replace(":", "_").replace("/", "_")


def _episode_length(task: str) -> int:
    import gymnasium as gym

    steps = gym.spec(raw_id(task)).max_episode_steps
    if steps is None:
        raise SystemExit(f"{raw_id(task)} declares no max_episode_steps: fraction solved needs one")
    return int(steps)


def default_dynamics(task: str) -> Path | None:
    """The first checkpoint found for ``task``: shipped, then in the cache."""
    from jose_gym.pretrained import available, pretrained_path

    name = f"{_slug(task).lower()}_rank15"
    if name in available():
        return Path(pretrained_path(name))
    cached = CACHE / f"{name}.pt"
    return cached if cached.is_file() else None


def _jose_cli(*arguments: str) -> None:
    command = [sys.executable, "-m", "jose_gym.cli", *arguments]
    print("$", shlex.join(command), flush=True)
    subprocess.run(command, check=True)


def ensure_play(task: str, path: Path, steps: int, seed: int = 0) -> Path:
    """The play file at ``path``, recorded with ``jose play`` (pink noise) if missing."""
    if not path.is_file():
        path.parent.mkdir(parents=True, exist_ok=True)
        _jose_cli(
            "play", raw_id(task), "--steps", str(steps), "--seed", str(seed), "--out", str(path)
        )
    return path


def checkpoint_play(dynamics: Path) -> Path | None:
    """The play file a ``jose pretrain --play`` checkpoint was fitted on, if it still exists."""
    from jose_gym.dynamics import load_dynamics

    metadata = getattr(load_dynamics(dynamics), "checkpoint_metadata", None) or {}
    play = metadata.get("play_file")
    return Path(play) if play and Path(play).is_file() else None


def load_play_commands(play: Path) -> np.ndarray:
    from jose_gym.body.play import PlayData

    return PlayData.load(play).actions


def _unit_of(env: Any) -> Callable[[np.ndarray], np.ndarray]:
    """Inner (muscle) env action to unit coordinates ``[-1, 1]``."""
    from jose_gym.body.finite_difference import actuator_env

    space = actuator_env(env).action_space
    centre = (space.high.astype(np.float64) + space.low) / 2.0
    half = (space.high.astype(np.float64) - space.low) / 2.0
    return lambda inner: (np.asarray(inner, np.float64) - centre) / half


class VariantFactory:
    """Makes the env of a variant (training or evaluation) and reads its muscle commands."""

    def __init__(self, settings: RunSettings, run_dir: Path, static_basis: np.ndarray | None):
        self.settings = settings
        self.run_dir = run_dir
        self.static_basis = static_basis
        self.synergies: Any = None
        if settings.variant == "sar":
            self.synergies = self._sar_synergies()

    def _sar_synergies(self) -> Any:
        from jose_gym.baselines import SARSynergies, load_synergies, save_synergies

        path = self.run_dir / "synergies.npz"
        legacy = self.run_dir / "synergies.pkl"  # an older run's: refused, with how to convert
        if path.is_file() or legacy.is_file():
            return load_synergies(path if path.is_file() else legacy, kind="sar")
        commands = load_play_commands(Path(self.settings.play))
        synergies = SARSynergies.fit(
            commands, n_synergies=self.settings.n_synergies, seed=self.settings.seed
        )
        save_synergies(synergies, path)
        return synergies

    def make(self, *, evaluation: bool = False) -> Any:
        import gymnasium as gym

        from jose_gym import JoSEActionWrapper
        from jose_gym.baselines import SARActionWrapper
        from jose_gym.baselines.static_subspace import StaticSubspaceActionWrapper

        s = self.settings
        if s.variant.startswith("jose"):
            kwargs = {
                "dynamics": s.dynamics,
                "learn": False,
                "thompson": "off" if evaluation else s.thompson,
                "seed": s.seed + (1 if evaluation else 0),
            }
            if _is_jose_task(s.task):
                return gym.make(f"JoSE-{s.task}-v0", **kwargs)
            return JoSEActionWrapper(gym.make(s.task), **kwargs)
        env = gym.make(raw_id(s.task))
        if s.variant == "raw":
            return env
        if s.variant.startswith("static"):
            return StaticSubspaceActionWrapper(env, self.static_basis)
        if s.variant == "sar":
            return SARActionWrapper(env, self.synergies)
        raise ValueError(f"unknown variant {s.variant!r}; use one of {VARIANTS + EXTRA_VARIANTS}")

    @staticmethod
    def command_reader(env: Any) -> Callable[[np.ndarray, dict], np.ndarray]:
        """``(action, info) -> unit muscle command`` of a step of ``env``."""
        import gymnasium as gym

        unit = _unit_of(env)
        wrapper = env
        while isinstance(wrapper, gym.Wrapper) and not isinstance(wrapper, gym.ActionWrapper):
            wrapper = wrapper.env
        if isinstance(wrapper, gym.ActionWrapper) and not hasattr(wrapper, "manifold"):
            return lambda action, info: unit(wrapper.action(action))

        def read(action: np.ndarray, info: dict) -> np.ndarray:
            if "jose" in info:
                return unit(info["jose"]["muscle_action"])
            from jose_gym.body.finite_difference import actuator_env

            space = actuator_env(env).action_space
            return unit(np.clip(action, space.low, space.high))

        return read


# --------------------------------------------------------------------------- one run


def _sem(values: Sequence[float]) -> float:
    values = np.asarray(values, np.float64)
    return float(values.std(ddof=1) / math.sqrt(values.size)) if values.size > 1 else 0.0


def _effective_dims(commands: np.ndarray) -> float:
    """Participation ratio of the covariance of the commands: ``(sum l)^2 / sum l^2``."""
    if commands.shape[0] < 2:
        return float("nan")
    eig = np.clip(np.linalg.eigvalsh(np.cov(commands, rowvar=False)), 0.0, None)
    return float(eig.sum() ** 2 / max((eig**2).sum(), 1e-300))


class Evaluator:
    """Deterministic evaluation on fixed episode seeds, with command statistics."""

    def __init__(self, factory: VariantFactory, episodes: int, max_steps: int) -> None:
        self.env = factory.make(evaluation=True)
        self.read = factory.command_reader(self.env)
        self.episodes = episodes
        self.max_steps = max_steps

    def __call__(self, agent: Any, normalizer: Any) -> dict[str, float]:
        import torch

        returns, solved, lengths, commands, observations = [], [], [], [], []
        distances: list[float] = []
        for episode in range(self.episodes):
            obs, _ = self.env.reset(seed=EVAL_SEED + episode)
            total, hits, steps, done = 0.0, 0.0, 0, False
            while not done:
                norm = normalizer.normalize_obs(obs)
                observations.append(norm)
                action, _ = agent.predict(norm, deterministic=True)
                obs, reward, terminated, truncated, info = self.env.step(action)
                commands.append(self.read(action, info))
                total += float(reward)
                hits += float(bool(info.get("solved", False)))
                if "reach" in info:  # MyoSuite reach tasks: minus the tip-target distance
                    distances.append(-float(info["reach"]))
                steps += 1
                done = terminated or truncated
            returns.append(total)
            solved.append(hits / self.max_steps)
            lengths.append(steps)
        u = np.asarray(commands, np.float64)
        row = {
            "return_mean": float(np.mean(returns)),
            "return_sem": _sem(returns),
            "solved_mean": float(np.mean(solved)),
            "solved_sem": _sem(solved),
            "length_mean": float(np.mean(lengths)),
            "distance": float(np.mean(distances)) if distances else float("nan"),
            "saturated": float((np.abs(u) > SATURATION).mean()),
            "abs_command": float(np.abs(u).mean()),
            "command_dims": _effective_dims(u),
            "ent_coef": float("nan"),
            "action_std": float("nan"),
        }
        log_ent = getattr(agent, "log_ent_coef", None)
        if log_ent is not None:
            row["ent_coef"] = float(torch.exp(log_ent.detach()).item())
        with torch.no_grad():
            obs_t = torch.as_tensor(np.asarray(observations, np.float32))
            if hasattr(agent.policy, "actor"):  # SAC: the Gaussian before the tanh
                _, log_std, _ = agent.policy.actor.get_action_dist_params(obs_t)
                row["action_std"] = float(log_std.exp().mean())
            elif hasattr(agent.policy, "log_std"):  # PPO: state-independent std
                row["action_std"] = float(agent.policy.log_std.exp().mean())
        return row


def _write_json(path: Path, data: dict[str, Any]) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n")
    os.replace(tmp, path)


def _build_agent(settings: RunSettings, venv: Any) -> Any:
    from stable_baselines3 import PPO, SAC

    policy_kwargs = {"net_arch": list(settings.net_arch)}
    if settings.algo == "sac":
        return SAC(
            "MlpPolicy",
            venv,
            learning_rate=settings.learning_rate,
            buffer_size=settings.buffer_size,
            learning_starts=settings.learning_starts,
            batch_size=settings.batch_size,
            tau=settings.tau,
            gamma=settings.gamma,
            train_freq=settings.train_freq,
            gradient_steps=settings.gradient_steps,
            policy_kwargs=policy_kwargs,
            seed=settings.seed,
            verbose=0,
        )
    if settings.algo == "ppo":
        return PPO(
            "MlpPolicy",
            venv,
            learning_rate=settings.learning_rate,
            n_steps=settings.n_steps,
            batch_size=settings.batch_size,
            n_epochs=settings.n_epochs,
            gamma=settings.gamma,
            policy_kwargs=policy_kwargs,
            seed=settings.seed,
            verbose=0,
        )
    raise ValueError(f"unknown algo {settings.algo!r}: use sac or ppo")


def train_one(settings: RunSettings, run_dir: Path, static_basis: np.ndarray | None) -> dict:
    """Train one (variant, seed) run into ``run_dir``; returns its ``result.json``."""
    import torch
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    torch.set_num_threads(1)
    if run_dir.exists():
        shutil.rmtree(run_dir)  # an incomplete run starts over
    run_dir.mkdir(parents=True)
    _write_json(run_dir / "settings.json", settings.to_json())
    factory = VariantFactory(settings, run_dir, static_basis)
    n_envs = settings.n_envs if settings.algo == "ppo" else 1
    venv = VecNormalize(
        DummyVecEnv([lambda: Monitor(factory.make()) for _ in range(n_envs)]),
        norm_obs=True,
        norm_reward=False,
        clip_obs=10.0,
        gamma=settings.gamma,
    )
    agent = _build_agent(settings, venv)
    evaluator = Evaluator(factory, settings.eval_episodes, _episode_length(settings.task))
    csv_path = run_dir / "evaluations.csv"
    start = time.perf_counter()
    rows: list[dict[str, float]] = []
    label = f"{settings.variant}-s{settings.seed}"

    def evaluate(timesteps: int) -> None:
        row = {"timesteps": timesteps, "wall_s": time.perf_counter() - start}
        row.update(evaluator(agent, venv))
        rows.append(row)
        new = not csv_path.exists()
        with csv_path.open("a", newline="") as file:
            writer = csv.DictWriter(file, fieldnames=EVAL_COLUMNS)
            if new:
                writer.writeheader()
            writer.writerow({key: row[key] for key in EVAL_COLUMNS})
        rate = timesteps / max(row["wall_s"], 1e-9)
        print(
            f"  {label} {timesteps:>7d} steps {row['wall_s']:6.0f} s ({rate:5.1f}/s) "
            f"return {row['return_mean']:8.2f} ± {row['return_sem']:5.2f} "
            f"solved {row['solved_mean']:.3f} sat {row['saturated']:.2f} "
            f"dims {row['command_dims']:.1f} ent {row['ent_coef']:.3g}",
            flush=True,
        )

    class Every(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.next = settings.eval_freq

        def _on_step(self) -> bool:
            if self.num_timesteps >= self.next:
                evaluate(self.num_timesteps)
                self.next += settings.eval_freq
            return True

    evaluate(0)
    agent.learn(settings.steps, callback=Every(), progress_bar=False)
    if rows[-1]["timesteps"] != agent.num_timesteps:
        evaluate(agent.num_timesteps)
    final = rows[-1]
    result = {
        "label": label,
        "final_timesteps": int(final["timesteps"]),
        "final_solved": final["solved_mean"],
        "final_return": final["return_mean"],
        "wall_s": time.perf_counter() - start,
        "train_steps_per_s": agent.num_timesteps / (time.perf_counter() - start),
        "final_evaluation": final,
        "torch": torch.__version__,
    }
    _write_json(run_dir / "result.json", result)
    venv.close()
    evaluator.env.close()
    return result


# --------------------------------------------------------------------------- static basis


def fit_static_basis(kind: str, play: Path, dynamics: Path | None, k: int, out: Path) -> np.ndarray:
    """The static ``m x k`` basis (cached at ``out``) and its description next to it."""
    from jose_gym.baselines.static_subspace import mean_subspace_basis, pca_basis

    if out.is_file():
        return np.load(out)
    commands = load_play_commands(play)
    centred = commands - commands.mean(axis=0)
    variances = np.linalg.svd(centred, compute_uv=False) ** 2 / (len(commands) - 1)
    info: dict[str, Any] = {
        "kind": kind,
        "play": str(play),
        "k": k,
        "play_command_variance_spectrum": variances.round(5).tolist(),
        "top_k_variance_share": float(variances[:k].sum() / variances.sum()),
    }
    if kind == "pca":
        basis = pca_basis(commands, k)
    elif kind == "frechet":
        import torch

        from jose_gym.body.play import PlayData
        from jose_gym.dynamics import load_dynamics
        from jose_gym.manifold.basis import apply_basis

        model = load_dynamics(dynamics).float().eval()
        states = PlayData.load(play).states
        rows = np.random.default_rng(0).choice(len(states), min(5000, len(states)), False)
        with torch.no_grad():
            rank = k if model.rank is None else None  # a full-rank model: its top-k manifold
            spans = model.precoder(torch.as_tensor(states[np.sort(rows)]), rank=rank).numpy()
        basis = mean_subspace_basis(apply_basis(spans, "symmetric"))
        info["frechet_states"] = int(rows.size)
    else:
        raise SystemExit(f"--static-basis must be pca or frechet, got {kind!r}")
    out.parent.mkdir(parents=True, exist_ok=True)
    np.save(out, basis)
    _write_json(out.with_suffix(".json"), info)
    return basis


# --------------------------------------------------------------------------- aggregation


def _read_csv(path: Path) -> dict[str, np.ndarray]:
    with path.open() as file:
        rows = list(csv.DictReader(file))
    return {key: np.array([float(row[key]) for row in rows]) for key in rows[0]}


def _complete_runs(task_dir: Path, variants: Sequence[str]) -> dict[str, list[Path]]:
    runs: dict[str, list[Path]] = {}
    for variant in variants:
        found = sorted(
            (p for p in task_dir.glob(f"{variant}-s*") if (p / "result.json").is_file()),
            key=lambda p: int(p.name.rsplit("-s", 1)[1]),
        )
        if found:
            runs[variant] = found
    return runs


def _fmt(value: float, digits: int) -> str:
    return f"{value:.{digits}f}"


def aggregate(task: str, variants: Sequence[str], root: Path, reps: int = 20_000) -> str:
    """Write ``summary.md`` and ``learning_curves.png`` of the complete runs; returns the table."""
    from matplotlib.figure import Figure

    from jose_gym.atomic import atomic_savefig
    from jose_gym.experiments.statistics import interval_estimates
    from jose_gym.experiments.statistics import rliable_version as _rliable_version

    task_dir = root / _slug(task)
    runs = _complete_runs(task_dir, variants)
    if not runs:
        return "no complete runs yet"
    curves = {v: [_read_csv(p / "evaluations.csv") for p in paths] for v, paths in runs.items()}
    results = {
        v: [json.loads((p / "result.json").read_text()) for p in paths] for v, paths in runs.items()
    }
    settings = {
        v: json.loads((paths[0] / "settings.json").read_text()) for v, paths in runs.items()
    }
    final = {
        metric: {v: np.array([r[f"final_{metric}"] for r in results[v]]) for v in runs}
        for metric in ("solved", "return")
    }
    # the curve average after the start: less noisy than one final evaluation
    average = {
        metric: {v: np.array([c[f"{metric}_mean"][1:].mean() for c in curves[v]]) for v in runs}
        for metric in ("solved", "return")
    }
    late = {  # the last LATE evaluations: a final score with less single-episode noise
        metric: {v: np.array([c[f"{metric}_mean"][-LATE:].mean() for c in curves[v]]) for v in runs}
        for metric in ("solved", "return")
    }
    tables = {"final": final, "average": average, "late": late}
    estimates = {}
    backend = ""
    for name, table in tables.items():
        for metric, scores in table.items():
            estimates[name, metric], backend = interval_estimates(scores, reps, seed=0)

    lines = [f"# Latent-action learning comparison: {task}", ""]
    base = settings[next(iter(runs))]
    lines += [
        f"Algorithm: Stable-Baselines3 {base['algo'].upper()} (unmodified), "
        f"{base['steps']} env steps per run, evaluation every {base['eval_freq']} steps on "
        f"{base['eval_episodes']} deterministic episodes (seeds {EVAL_SEED}..."
        f"{EVAL_SEED + base['eval_episodes'] - 1}, the same for every variant); fraction solved "
        "= solved steps / maximum episode length.",
        "",
        f"Statistics: IQM with 95 % stratified-bootstrap CI ({reps} resamples of the seeds; "
        f"{backend}; rliable installed: {_rliable_version()}), and mean ± s.e.m. over seeds.",
        "",
    ]

    def table(name: str, title: str) -> list[str]:
        out = [
            f"## {title}",
            "",
            "| variant | seeds | steps | fraction solved: IQM [95% CI] | mean ± s.e.m. "
            "| return: IQM [95% CI] | mean ± s.e.m. |",
            "| :-- | --: | --: | --: | --: | --: | --: |",
        ]
        for v in runs:
            cells = []
            for metric, digits in (("solved", 3), ("return", 1)):
                scores = tables[name][metric][v]
                point, low, high = estimates[name, metric][v]
                cells.append(f"{_fmt(point, digits)} [{_fmt(low, digits)}, {_fmt(high, digits)}]")
                cells.append(f"{_fmt(scores.mean(), digits)} ± {_fmt(_sem(scores), digits)}")
            steps = int(np.median([r["final_timesteps"] for r in results[v]]))
            out.append(f"| {v} | {len(runs[v])} | {steps} | " + " | ".join(cells) + " |")
        return [*out, ""]

    lines += table("final", "Final evaluation")
    lines += table("late", f"Average over the last {LATE} evaluations")
    lines += table("average", "Average over the evaluations after step 0 (area under the curve)")
    lines += ["## Per seed (final fraction solved / final return)", ""]
    for v in runs:
        per_seed = ", ".join(
            f"s{p.name.rsplit('-s', 1)[1]}: {r['final_solved']:.3f} / {r['final_return']:.1f}"
            for p, r in zip(runs[v], results[v], strict=True)
        )
        lines.append(f"- {v}: {per_seed}")
    lines += [
        "",
        "## Muscle commands and policy at the final evaluation (mean over seeds)",
        "",
        f"saturated: share of unit commands with |u| > {SATURATION}; |u|: mean magnitude; "
        "dims: participation ratio of the commands' covariance (effective dimension); "
        "ent_coef: SAC's entropy coefficient; action std: the policy's Gaussian std (mean "
        "over action dims, before SAC's tanh); steps/s: training throughput.",
        "",
        "| variant | saturated | abs u | dims | ent_coef | action std | episode length "
        "| tip distance | wall s / run | steps/s |",
        "| :-- | --: | --: | --: | --: | --: | --: | --: | --: | --: |",
    ]
    for v in runs:
        ev = [r["final_evaluation"] for r in results[v]]

        def mean(key: str, ev: list[dict] = ev) -> float:
            return float(np.mean([e[key] for e in ev]))

        lines.append(
            f"| {v} | {mean('saturated'):.3f} | {mean('abs_command'):.3f} | "
            f"{mean('command_dims'):.1f} | {mean('ent_coef'):.3g} | {mean('action_std'):.3f} | "
            f"{mean('length_mean'):.1f} | {mean('distance'):.3f} | "
            f"{np.mean([r['wall_s'] for r in results[v]]):.0f} | "
            f"{np.mean([r['train_steps_per_s'] for r in results[v]]):.1f} |"
        )
    max_steps = _episode_length(task)
    lines += [
        "",
        "## Along the curves (evaluations after step 0; mean ± s.e.m. over seeds)",
        "",
        "full-length: share of evaluations whose episode ran to the time limit (no early "
        "termination); tip distance: mean tip-target distance over the evaluation steps "
        "(MyoSuite reach tasks); first return > 0: env steps of the first evaluation with a "
        "positive return (median over seeds; never: counted as the budget).",
        "",
        "| variant | full-length | tip distance (m) | first return > 0 (median) |",
        "| :-- | --: | --: | --: |",
    ]
    for v in runs:
        full = [float((c["length_mean"][1:] >= max_steps).mean()) for c in curves[v]]
        dist = [float(np.nanmean(c["distance"][1:])) for c in curves[v]]
        first = []
        for c in curves[v]:
            hit = np.nonzero(c["return_mean"][1:] > 0)[0]
            first.append(c["timesteps"][1:][hit[0]] if hit.size else c["timesteps"][-1])
        lines.append(
            f"| {v} | {np.mean(full):.2f} ± {_sem(full):.2f} | {np.mean(dist):.3f} ± "
            f"{_sem(dist):.3f} | {np.median(first):.0f} |"
        )
    lines += ["", "## Settings", "", "```json", json.dumps(settings, indent=1), "```", ""]
    (task_dir / "summary.md").write_text("\n".join(lines))

    keys = ["solved_mean", "return_mean"]
    if all(np.isfinite(c["distance"]).all() for cs in curves.values() for c in cs):
        keys.append("distance")
    fig = Figure(figsize=(5.5 * len(keys), 4))
    axes = fig.subplots(1, len(keys))
    for v in runs:
        steps = curves[v][0]["timesteps"]
        n = min(len(c["timesteps"]) for c in curves[v])
        for ax, key in zip(axes, keys, strict=True):
            values = np.stack([c[key][:n] for c in curves[v]])
            mean = values.mean(0)
            sem = values.std(0, ddof=1) / math.sqrt(len(values)) if len(values) > 1 else 0 * mean
            ax.plot(steps[:n], mean, label=f"{v} ({len(values)} seeds)")
            ax.fill_between(steps[:n], mean - sem, mean + sem, alpha=0.2)
    axes[0].set_ylabel("fraction solved")
    axes[1].set_ylabel("return")
    if len(keys) == 3:
        axes[2].set_ylabel("mean tip-target distance (m)")
    for ax in axes:
        ax.set_xlabel("env steps")
        ax.grid(alpha=0.3)
    axes[-1].legend()
    fig.suptitle(f"{task}: SB3 {base['algo'].upper()}, mean ± s.e.m. over seeds")
    fig.tight_layout()
    atomic_savefig(fig, task_dir / "learning_curves.png", dpi=120)
    return "\n".join(table("final", "Final evaluation"))


# --------------------------------------------------------------------------- diagnostics


def _rollouts(env: Any, reader: Callable, episodes: int, max_steps: int, seed: int) -> dict:
    """Uniform random actions in ``env``'s action box: return, length, commands, distance."""
    env.action_space.seed(seed)
    returns, lengths, solved, commands, distances = [], [], [], [], []
    for episode in range(episodes):
        env.reset(seed=EVAL_SEED + episode)
        total, steps, hits, done = 0.0, 0, 0.0, False
        while not done:
            action = env.action_space.sample()
            _, reward, terminated, truncated, info = env.step(action)
            commands.append(reader(action, info))
            if "reach" in info:
                distances.append(-float(info["reach"]))
            total += float(reward)
            hits += float(bool(info.get("solved", False)))
            steps += 1
            done = terminated or truncated
        returns.append(total)
        lengths.append(steps)
        solved.append(hits / max_steps)
    u = np.asarray(commands, np.float64)
    return {
        "return": f"{np.mean(returns):.1f} ± {_sem(returns):.1f}",
        "length": float(np.mean(lengths)),
        "solved": float(np.mean(solved)),
        "distance": float(np.mean(distances)) if distances else float("nan"),
        "saturated": float((np.abs(u) > SATURATION).mean()),
        "abs_command": float(np.abs(u).mean()),
        "command_dims": _effective_dims(u),
        "per_muscle_std": float(u.std(axis=0).mean()),
    }


def diagnose(
    base: dict[str, Any], bases: dict[str, np.ndarray], task_dir: Path, episodes: int
) -> dict[str, Any]:
    """Manifold and action-space statistics behind the learning curves (no training).

    The Thompson spread of the frozen manifold (MC-dropout samples against the deterministic
    precoder), its variation over play states (distance to its Fréchet mean), where the static
    basis sits, and uniform-random-action rollouts of every variant (return, episode length,
    tip distance, saturation and effective dimension of the muscle commands).
    """
    import torch

    from jose_gym.baselines.static_subspace import mean_subspace_basis
    from jose_gym.body.play import PlayData
    from jose_gym.dynamics import load_dynamics
    from jose_gym.manifold.basis import apply_basis
    from jose_gym.math.grassmann import normalized_chordal_distance

    out: dict[str, Any] = {"task": base["task"], "episodes": episodes}
    static_basis = bases.get("static")
    if base["dynamics"] is not None and base["play"] is not None:
        model = load_dynamics(base["dynamics"]).float().eval()
        play = PlayData.load(base["play"])
        rows = np.sort(np.random.default_rng(0).choice(len(play), min(300, len(play)), False))
        states = torch.as_tensor(play.states[rows])
        with torch.no_grad():
            rank = base["rank"] if model.rank is None else None  # full rank: its top-k
            det = model.precoder(states, rank=rank).numpy()
            det = torch.as_tensor(apply_basis(det, "symmetric"))
            samples = model.precoder(states, n_samples=10, rank=rank).numpy()
        samples = torch.as_tensor(
            apply_basis(samples.reshape(-1, *samples.shape[-2:]), "symmetric")
        ).reshape(10, *det.shape)
        mean = torch.as_tensor(mean_subspace_basis(det.numpy()))
        m, k = det.shape[-2:]
        random = torch.linalg.qr(torch.randn(200, m, k, generator=torch.Generator().manual_seed(0)))
        commands = play.actions - play.actions.mean(axis=0)
        variances = np.linalg.svd(commands, compute_uv=False) ** 2
        out["manifold"] = {
            "states": int(rows.size),
            "thompson_sample_vs_deterministic": float(
                normalized_chordal_distance(samples, det[None].expand_as(samples)).mean()
            ),
            "state_vs_frechet_mean": float(
                normalized_chordal_distance(det, mean[None].expand_as(det)).mean()
            ),
            "random_subspace_vs_frechet_mean": float(
                normalized_chordal_distance(random[0], mean[None].expand_as(random[0])).mean()
            ),
            "play_top_k_variance_share": float(variances[:k].sum() / variances.sum()),
            "play_variance_share_if_isotropic": k / m,
        }
        if static_basis is not None:
            basis = torch.as_tensor(static_basis, dtype=torch.float32)
            out["manifold"]["static_basis_vs_frechet_mean"] = float(
                normalized_chordal_distance(basis, mean.float())
            )
            out["manifold"]["static_basis_vs_state_manifold"] = float(
                normalized_chordal_distance(basis[None].expand_as(det), det).mean()
            )
    rollouts = {}
    for variant in (*VARIANTS, *EXTRA_VARIANTS):
        if variant != "raw" and base["dynamics"] is None and variant.startswith("jose"):
            continue
        if variant.startswith("static") and variant not in bases:
            continue
        if variant == "sar" and base["play"] is None:
            continue
        settings = RunSettings(**_variant_settings(dict(base, seed=0), variant))
        folder = task_dir / "diagnostics" / variant
        folder.mkdir(parents=True, exist_ok=True)
        factory = VariantFactory(settings, folder, bases.get(variant))
        env = factory.make()
        rollouts[variant] = _rollouts(
            env, factory.command_reader(env), episodes, _episode_length(base["task"]), seed=0
        )
        env.close()
        print(f"  random actions, {variant}: {rollouts[variant]}", flush=True)
    out["random_action_rollouts"] = rollouts
    _write_json(task_dir / "diagnostics.json", out)
    return out


# --------------------------------------------------------------------------- command line


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--task", default="myoHandReachFixed-v0", help="JoSE task name or a MyoSuite id")
    p.add_argument(
        "--variants", nargs="+", default=list(VARIANTS), choices=VARIANTS + EXTRA_VARIANTS
    )
    p.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2, 3, 4])
    p.add_argument("--steps", type=int, default=25_000, help="env steps per run")
    p.add_argument("--eval-freq", type=int, default=1_000)
    p.add_argument(
        "--eval-episodes",
        type=int,
        default=1,
        help="deterministic evaluation episodes (1 suffices for a task that resets "
        "deterministically, such as myoHandReachFixed-v0; use 10 for random targets)",
    )
    p.add_argument("--algo", choices=("sac", "ppo"), default="sac")
    p.add_argument("--net-arch", default="256,256", help="hidden widths of actor and critic")
    p.add_argument("--lr", type=float, default=3e-4)
    p.add_argument("--batch-size", type=int, default=256)
    p.add_argument("--gamma", type=float, default=0.98)
    p.add_argument("--buffer-size", type=int, default=300_000, help="SAC")
    p.add_argument("--learning-starts", type=int, default=1_000, help="SAC")
    p.add_argument("--train-freq", type=int, default=4, help="SAC: env steps per update round")
    p.add_argument("--gradient-steps", type=int, default=1, help="SAC: updates per round")
    p.add_argument("--tau", type=float, default=0.02, help="SAC")
    p.add_argument("--n-envs", type=int, default=8, help="PPO")
    p.add_argument("--n-steps", type=int, default=256, help="PPO: steps per env per rollout")
    p.add_argument("--n-epochs", type=int, default=10, help="PPO")
    p.add_argument("--rank", type=int, default=15, help="k of the latent variants")
    p.add_argument("--dynamics", type=Path, help="checkpoint (default: shipped or cached)")
    p.add_argument("--thompson", choices=("step", "episode", "off"), default="step")
    p.add_argument("--static-basis", choices=("pca", "frechet"), default="pca")
    p.add_argument(
        "--play",
        type=Path,
        help="play file of the static and SAR fits (default: the checkpoint's --play file, "
        "else CACHE/<task>_play<steps>.npz, recorded if missing)",
    )
    p.add_argument("--play-steps", type=int, default=60_000, help="if play must be recorded")
    p.add_argument("--n-synergies", type=int, default=20, help="SAR (the paper's 20)")
    p.add_argument("--root", type=Path, default=ROOT)
    p.add_argument("--reps", type=int, default=20_000, help="bootstrap resamples")
    p.add_argument("--aggregate-only", action="store_true")
    p.add_argument(
        "--diagnose",
        type=int,
        default=0,
        metavar="EPISODES",
        help="before training: manifold statistics and this many uniform-random-action "
        "episodes per variant, into ROOT/<task>/diagnostics.json (no training)",
    )
    p.add_argument(
        "--quick",
        action="store_true",
        help="smoke test (< 2 min): MuscleFinger, 1 seed, 600 steps, a tiny fitted manifold, "
        "into ROOT/quick",
    )
    args = p.parse_args(argv)
    if args.quick:
        args.task, args.seeds, args.steps, args.eval_freq, args.eval_episodes = (
            "MuscleFinger",
            [0],
            600,
            300,
            2,
        )
        args.learning_starts, args.rank, args.n_synergies, args.play_steps = 200, 3, 3, 2000
        args.net_arch, args.root = "32,32", args.root / "quick"
    return args


def _quick_dynamics(task: str, play: Path, rank: int) -> Path:
    out = CACHE / "quick" / f"{_slug(task).lower()}_rank{rank}.pt"
    if not out.is_file():
        _jose_cli(
            "pretrain", raw_id(task), "--play", str(play), "--rank", str(rank), "--hidden", "64,64",
            "--train-steps", "300", "--lr", "3e-3", "--dropout", "0.1", "--seed", "0",
            "--threads", "1", "--no-progress", "--out", str(out),
        )  # fmt: skip
    return out


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    _register()
    import torch

    torch.set_num_threads(1)
    task_dir = args.root / _slug(args.task)
    if args.aggregate_only:
        print(aggregate(args.task, VARIANTS + EXTRA_VARIANTS, args.root, args.reps))
        return 0
    task_dir.mkdir(parents=True, exist_ok=True)
    latent = [v for v in args.variants if v != "raw"]
    dynamics = play = None
    if latent:
        if args.quick:
            play = ensure_play(args.task, CACHE / "quick" / "finger_play.npz", args.play_steps)
            dynamics = args.dynamics or _quick_dynamics(args.task, play, args.rank)
        else:
            dynamics = args.dynamics or default_dynamics(args.task)
            needs = any(v.startswith("jose") or v == "static-frechet" for v in latent)
            needs = needs or ("static" in latent and args.static_basis == "frechet")
            if dynamics is None and needs:
                raise SystemExit(
                    f"no checkpoint for {args.task}: fit one with\n  jose pretrain "
                    f"{raw_id(args.task)} --play-steps 60000 --train-steps 8000 --lr 3e-3 "
                    "--lr-schedule linear --dropout 0.5 --seed 0 --threads 1 "
                    f"--out {CACHE}/{_slug(args.task).lower()}_rank15.pt\nor pass --dynamics"
                )
            play = args.play or (checkpoint_play(dynamics) if dynamics else None)
            if play is None:
                play = CACHE / f"{_slug(args.task).lower()}_play{args.play_steps}.npz"
                ensure_play(args.task, play, args.play_steps)
    kinds = {"static": args.static_basis, "static-frechet": "frechet"}
    wanted = [v for v in kinds if v in args.variants or args.diagnose]
    if dynamics is None:
        wanted = [v for v in wanted if kinds[v] != "frechet"]
    bases = {
        v: fit_static_basis(
            kinds[v],
            play,
            dynamics,
            args.rank,
            task_dir / f"static_basis_{kinds[v]}_k{args.rank}.npy",
        )
        for v in wanted
        if play is not None
    }
    base = {
        "task": args.task,
        "seed": 0,
        "algo": args.algo,
        "steps": args.steps,
        "eval_freq": args.eval_freq,
        "eval_episodes": args.eval_episodes,
        "net_arch": tuple(int(w) for w in str(args.net_arch).split(",")),
        "learning_rate": args.lr,
        "batch_size": args.batch_size,
        "gamma": args.gamma,
        "buffer_size": args.buffer_size,
        "learning_starts": args.learning_starts,
        "train_freq": args.train_freq,
        "gradient_steps": args.gradient_steps,
        "tau": args.tau,
        "n_envs": args.n_envs,
        "n_steps": args.n_steps,
        "n_epochs": args.n_epochs,
        "rank": args.rank,
        "dynamics": None if dynamics is None else str(dynamics),
        "thompson": args.thompson,
        "static_basis": args.static_basis,
        "play": None if play is None else str(play),
        "n_synergies": args.n_synergies,
    }
    if args.algo == "ppo":
        base.update(buffer_size=0, learning_starts=0, train_freq=0, gradient_steps=0, tau=0.0)
    else:
        base.update(n_envs=1, n_steps=0, n_epochs=0)
    if args.diagnose:
        diagnose(base, bases, task_dir, args.diagnose)
        return 0
    matrix = [(seed, variant) for seed in args.seeds for variant in args.variants]
    print(f"{args.task}: {len(matrix)} runs ({args.variants} x seeds {args.seeds}) -> {task_dir}")
    for index, (seed, variant) in enumerate(matrix, 1):
        settings = RunSettings(**_variant_settings(dict(base, seed=seed), variant))
        run_dir = task_dir / f"{variant}-s{seed}"
        done = run_dir / "result.json"
        if done.is_file():
            saved = json.loads((run_dir / "settings.json").read_text())
            if saved != settings.to_json():
                changed = sorted(k for k in saved if saved[k] != settings.to_json().get(k))
                raise SystemExit(
                    f"{run_dir} is complete with other settings ({changed}); use another --root "
                    "or remove it"
                )
            print(f"[{index}/{len(matrix)}] {run_dir.name}: complete, skipped", flush=True)
            continue
        print(f"[{index}/{len(matrix)}] {run_dir.name}: training", flush=True)
        result = train_one(settings, run_dir, bases.get(variant))
        print(
            f"[{index}/{len(matrix)}] {run_dir.name}: done in {result['wall_s']:.0f} s, final "
            f"solved {result['final_solved']:.3f} return {result['final_return']:.2f}",
            flush=True,
        )
        aggregate(args.task, VARIANTS + EXTRA_VARIANTS, args.root, min(args.reps, 2_000))
    print(aggregate(args.task, VARIANTS + EXTRA_VARIANTS, args.root, args.reps))
    print(f"summary: {task_dir / 'summary.md'}\ncurves: {task_dir / 'learning_curves.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

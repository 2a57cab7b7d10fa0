"""Pooled Table IV / Table V numbers on KeyTurnFixed, trained policies against random play.

``jose analyze contact|calibration`` writes one table per set of rollouts. This script makes
the same rollouts (the same seeds, sizes and MC-dropout seed as the commands in README.md),
keeps every transition's prediction error ``e``, uncertainty ``u``, epistemic part, contact
switch label ``c`` and the key's angle, and adds what one table cannot:

- the paper's linear mixed-effects model ``e ~ c + (1 | run)`` over the runs of one kind
  (statsmodels MixedLM, REML), and the same on ``log e``, and with ``log mean(y'^2)`` (how
  fast the hand moves) as a covariate;
- the key's angle: the fraction of each episode's steps with the key turned past the task's
  goal (3.14 rad, MyoSuite's ``solved``), so the trained rollouts can be seen to turn it;
- counts of contact switches per episode and per fingertip.

Writes ``pooled.json`` beside this file. Run from the repository root:

    nice -n 15 .venv/bin/python benchmarks/results/analysis/KeyTurnFixed/pooled.py
"""

from __future__ import annotations

import json
import sys
import time
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

import jose_gym  # noqa: F401  (registers the ids)
from jose_gym.analysis import collect_rollouts, collect_run_rollouts, load_run_policy
from jose_gym.analysis.checkpoints import resolve_checkpoint
from jose_gym.analysis.predictive import predictive_stats
from jose_gym.analysis.report import json_ready
from jose_gym.analysis.stats import pearson_r
from jose_gym.body.mujoco_access import BodyLayout
from jose_gym.dynamics import load_dynamics

TASK = "JoSE-KeyTurnFixed-Muscles-v0"
RUNS_ROOT = Path("benchmarks/runs/manipulation/keyturn_fixed")
RUNS = (
    "jose-s0",
    "jose-s5",
    "jose-s6",
    "frechet-s4",
    "frechet-s5",
    "frechet-s6",
    "raw-s5",
    "raw-s6",
)
RANDOM_SEEDS = (1000, 1001, 1002)
RANDOM_STEPS = 1000
STOCHASTIC_EPISODES = 5
SEED, MC_SEED, SAMPLES = 1000, 0, 50
KEY_QPOS = 23  # the key joint, the last of qpos (states are qpos, qvel, act)
GOAL = 3.14  # MyoSuite KeyTurn's goal_th: solved when the key angle exceeds it
HORIZON = 200
RANK = 15  # the shipped full-rank model's manifold: its top-15 row space (jose analyze's default)
OUT = Path(__file__).with_name("pooled.json")


def measure(model, rollouts) -> dict[str, np.ndarray]:
    stats = predictive_stats(
        model, rollouts.states, rollouts.actions, rollouts.targets, n_samples=SAMPLES, seed=MC_SEED
    )
    switched = rollouts.contacts_before != rollouts.contacts_after
    return {
        "e": stats.error,
        "u": stats.uncertainty,
        "epistemic": stats.epistemic,
        "c": rollouts.contact_switch,
        "tips_switched": switched.sum(axis=1),
        "tip_switch": switched,
        "contacts": rollouts.contacts_before,
        "speed2": (rollouts.targets.astype(np.float64) ** 2).mean(axis=1),
        "key": rollouts.next_states[:, KEY_QPOS].astype(np.float64),
        "episode": rollouts.episodes,
        "step": rollouts.steps,
    }


def summary(data: dict[str, np.ndarray], fingertips) -> dict:
    e, c = data["e"], data["c"]
    episodes = np.unique(data["episode"])
    solved = [float((data["key"][data["episode"] == k] > GOAL).sum() / HORIZON) for k in episodes]
    lengths = [int((data["episode"] == k).sum()) for k in episodes]
    switches = [int(c[data["episode"] == k].sum()) for k in episodes]

    def group(mask):
        x = e[mask]
        n = int(x.size)
        return {
            "count": n,
            "mean": float(x.mean()) if n else None,
            "sem": float(x.std(ddof=1) / np.sqrt(n)) if n > 1 else None,
            "median": float(np.median(x)) if n else None,
            "mean_speed2": float(data["speed2"][mask].mean()) if n else None,
            "mean_u": float(data["u"][mask].mean()) if n else None,
        }

    return {
        "transitions": int(e.size),
        "episodes": int(episodes.size),
        "episode_lengths": lengths,
        "switch_fraction": float(c.mean()),
        "switches_per_episode": switches,
        "multi_tip_switches": int((data["tips_switched"] > 1).sum()),
        "switch": group(c),
        "no_switch": group(~c),
        "difference": float(e[c].mean() - e[~c].mean()) if c.any() and (~c).any() else None,
        "log_ratio": float(np.log(e[c]).mean() - np.log(e[~c]).mean())
        if c.any() and (~c).any()
        else None,
        "pearson_u_e": pearson_r(data["u"], e),
        "pearson_epistemic_e": pearson_r(data["epistemic"], e),
        "mean_e": float(e.mean()),
        "solved_fraction_per_episode": solved,
        "max_key_angle_per_episode": [
            float(data["key"][data["episode"] == k].max()) for k in episodes
        ],
        "fingertips": {
            name: {
                "contact_rate": float(data["contacts"][:, i].mean()),
                "switches": int(data["tip_switch"][:, i].sum()),
            }
            for i, name in enumerate(fingertips)
        },
    }


def mixed_model(rows: list[dict[str, np.ndarray]], names: list[str]) -> dict:
    """Fits ``e ~ c``, ``log e ~ c`` and ``log e ~ c + log speed2``, each with ``(1 | run)``."""
    import pandas as pd
    import statsmodels.formula.api as smf

    frame = pd.concat(
        [
            pd.DataFrame(
                {
                    "e": d["e"],
                    "loge": np.log(d["e"]),
                    "c": d["c"].astype(float),
                    "logv": np.log(d["speed2"]),
                    "run": name,
                }
            )
            for d, name in zip(rows, names, strict=True)
        ]
    )
    fits = {}
    for key, formula in (
        ("e", "e ~ c"),
        ("log_e", "loge ~ c"),
        ("log_e_given_speed", "loge ~ c + logv"),
    ):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            fit = smf.mixedlm(formula, frame, groups=frame["run"]).fit(reml=True)
        fits[key] = {
            "beta": float(fit.params["c"]),
            "se": float(fit.bse["c"]),
            "z": float(fit.tvalues["c"]),
            "p": float(fit.pvalues["c"]),
            "group_var": float(fit.cov_re.iloc[0, 0]),
            "runs": len(names),
            "transitions": len(frame),
        }
        if "logv" in fit.params:
            fits[key]["beta_log_speed2"] = float(fit.params["logv"])
    return fits


def main() -> int:
    torch.set_num_threads(1)
    started = time.time()
    env = gym.make(TASK)
    layout = BodyLayout.from_env(env)
    path = resolve_checkpoint(None, "KeyTurnFixed")
    model = load_dynamics(
        path,
        state_dim=layout.state_dim,
        target_dim=layout.target_dim,
        action_dim=layout.action_dim,
    )
    kinds: dict[str, dict[str, dict[str, np.ndarray]]] = {}
    fingertips = None
    for policy in ("pink", "latent"):
        for seed in RANDOM_SEEDS:
            rollouts = collect_rollouts(
                env,
                steps=RANDOM_STEPS,
                policy=policy,
                seed=seed,
                dynamics=model,
                rank=RANK,
                layout=layout,
            )
            fingertips = rollouts.fingertips
            kinds.setdefault(f"random {policy}", {})[f"{policy}-s{seed}"] = measure(model, rollouts)
            print(f"{policy} s{seed}: {time.time() - started:.0f} s", file=sys.stderr)
    env.close()
    for run in RUNS:
        with load_run_policy(RUNS_ROOT / run, "KeyTurnFixed") as acting:
            det = collect_run_rollouts(acting, episodes=1, seed=SEED, layout=layout)
            sto = collect_run_rollouts(
                acting, episodes=STOCHASTIC_EPISODES, seed=SEED, stochastic=True, layout=layout
            )
        family = run.split("-")[0]
        kinds.setdefault(f"trained {family}, deterministic", {})[run] = measure(model, det)
        kinds.setdefault(f"trained {family}, stochastic", {})[run] = measure(model, sto)
        print(f"{run}: {time.time() - started:.0f} s", file=sys.stderr)

    result: dict = {
        "task": TASK,
        "checkpoint": str(path),
        "mc_samples": SAMPLES,
        "mc_seed": MC_SEED,
        "goal": GOAL,
        "kinds": {},
    }
    for kind, runs in kinds.items():
        result["kinds"][kind] = {
            "runs": {name: summary(data, fingertips) for name, data in runs.items()},
            "mixed_model": mixed_model(list(runs.values()), list(runs)) if len(runs) > 1 else None,
        }
    # all trained JoSE-body policies that turn the key, pooled (the paper pools its runs)
    for mode in ("deterministic", "stochastic"):
        names, rows = [], []
        for kind, runs in kinds.items():
            if kind.startswith("trained") and kind.endswith(mode):
                names += list(runs)
                rows += list(runs.values())
        result["kinds"][f"all trained, {mode}"] = {"mixed_model": mixed_model(rows, names)}
    result["wall_s"] = time.time() - started
    OUT.write_text(json.dumps(json_ready(result), indent=1) + "\n")
    print(f"wrote {OUT} in {result['wall_s']:.0f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())

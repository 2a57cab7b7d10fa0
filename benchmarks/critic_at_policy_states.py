"""What the critic sees: trained SAC critics along their own policy's episode, per cell.

On ``JoSE-KeyTurnFixed-v0`` the JoSE manifold beat the raw muscles but not its own Fréchet
mean, and the simulator showed that reach is not what limits learning there
(``benchmarks/manifold_at_policy_states.py``). Issue 19 also asks what the critic sees. A
state-dependent latent changes what an action means from state to state, which could make
``Q(s, z)`` harder to fit than on one fixed subspace. This script measures that on the trained
runs: for each run it rolls out the run's deterministic policy once (the task resets the same
way every episode) and, at every step ``t`` of that episode, evaluates SB3 SAC's twin critics.

- **Error against the return.** ``Q(s_t, a_t)`` (the minimum of the twins, as SAC's target
  uses) against the discounted return that followed, bootstrapped at the episode's end by the
  critic itself, ``G_t = sum_{i >= t} gamma^(i-t) r_i + gamma^(T-t) Q(s_T, pi(s_T))``, as
  SB3 treats a time-limit truncation. Reported as the mean signed error (over-estimation
  bias) and the mean absolute error, both divided by the mean ``|G_t|`` of the episode so that
  cells with different returns compare.
  SAC's critic is a soft Q: its target adds ``gamma alpha E[-log pi(a'|s')]`` at each next
  state. ``soft_bias`` compares with that soft return instead (the entropy estimated by 16
  draws of the actor at each visited state); ``alpha`` is the run's final entropy coefficient.
- **Twin disagreement.** Mean ``|Q1 - Q2|`` over the episode, divided the same way.
- **How much the critic tells actions apart.** At each state, ``Q`` at 64 actions uniform in
  the action box: their standard deviation, and the action gap ``Q(s, pi(s)) - mean Q(s, a)``,
  both divided by the same scale; and the norm of ``dQ/da`` at the policy's action, per action
  dimension (``/ sqrt(dim)``), in the agent's own action units.

Output: ``--out`` (default ``benchmarks/results/critic_at_policy_states``), ``<run>.json`` per
run (skipped when present) and ``summary.md``: per-run figures and per-cell mean ± s.e.m.

Run (the runs need their local checkpoints)::

    python benchmarks/critic_at_policy_states.py benchmarks/runs/manipulation/keyturn_fixed/*-s*/
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

import jose_gym  # noqa: F401  (registers the ids)
from jose_gym.atomic import atomic_write_text
from jose_gym.check.measures import mean_sem

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from run_records import cell_and_seed, measured_runs  # the helper beside this script

OUT = Path(__file__).resolve().parent / "results" / "critic_at_policy_states"
ACTION_SAMPLES = 64


def episode(policy: Any) -> dict[str, np.ndarray]:
    """One deterministic episode: normalised observations, actions (agent units), rewards."""
    env = policy.eval_env
    normalize = policy.env.normalize_obs
    obs, _ = env.reset(seed=policy.spec.seed)
    seen, actions, rewards = [], [], []
    while True:
        s = normalize(obs[None])[0]
        action, _ = policy.agent.predict(s[None], deterministic=True)
        seen.append(s)
        actions.append(action[0])
        obs, reward, terminated, truncated, _ = env.step(action[0])
        rewards.append(float(reward))
        if terminated or truncated:
            break
    final = normalize(obs[None])[0]
    return {
        "obs": np.array(seen, np.float32),
        "actions": np.array(actions, np.float32),
        "rewards": np.array(rewards),
        "final": final.astype(np.float32),
        "terminated": bool(terminated),
    }


def policy_entropy(agent: Any, obs: torch.Tensor, samples: int = 16) -> np.ndarray:
    """``E[-log pi(a|s)]`` of the squashed-Gaussian actor at each state, by ``samples`` draws."""
    with torch.no_grad():
        total = torch.zeros(len(obs), dtype=torch.float64)
        for _ in range(samples):
            _, log_prob = agent.actor.action_log_prob(obs)
            total -= log_prob.double()
    return (total / samples).numpy()


def critic_figures(agent: Any, ep: dict[str, np.ndarray], seed: int) -> dict[str, float]:
    """The module docs' figures for one episode of a SAC ``agent``."""
    critic, policy = agent.critic, agent.policy
    obs = torch.as_tensor(ep["obs"])
    actions = torch.as_tensor(policy.scale_action(ep["actions"]), dtype=torch.float32)
    with torch.no_grad():
        q1, q2 = (q.squeeze(-1).double().numpy() for q in critic(obs, actions))
        final = torch.as_tensor(ep["final"])[None]
        final_action = policy.actor(final, deterministic=True)
        bootstrap = 0.0 if ep["terminated"] else float(torch.min(*critic(final, final_action)))
    q = np.minimum(q1, q2)
    alpha = float(agent.log_ent_coef.detach().exp()) if agent.log_ent_coef is not None else 0.0
    # the entropy bonus SAC's soft target adds at each next state, alpha * E[-log pi(a'|s')]
    entropy = np.append(policy_entropy(agent, obs[1:]), policy_entropy(agent, final))
    returns = np.empty_like(ep["rewards"])
    soft = np.empty_like(ep["rewards"])
    tail, soft_tail = bootstrap, bootstrap
    for t in range(len(returns) - 1, -1, -1):
        tail = ep["rewards"][t] + agent.gamma * tail
        soft_tail = ep["rewards"][t] + agent.gamma * (alpha * entropy[t] + soft_tail)
        returns[t], soft[t] = tail, soft_tail
    scale = float(np.mean(np.abs(returns)))

    rng = np.random.default_rng(seed)
    dim = actions.shape[1]
    spreads, gaps = [], []
    with torch.no_grad():
        for s, q_pi in zip(obs, q, strict=True):
            random = torch.as_tensor(rng.uniform(-1, 1, (ACTION_SAMPLES, dim)), dtype=torch.float32)
            q_random = torch.min(*critic(s.expand(ACTION_SAMPLES, -1), random)).squeeze(-1)
            spreads.append(float(q_random.std()))
            gaps.append(q_pi - float(q_random.mean()))
    probe = actions.clone().requires_grad_(True)
    torch.min(*critic(obs, probe)).sum().backward()
    slope = probe.grad.norm(dim=1).double().numpy() / np.sqrt(dim)
    return {
        "steps": len(returns),
        "return": float(ep["rewards"].sum()),
        "scale": scale,
        "alpha": alpha,
        "bias": float(np.mean(q - returns)) / scale,
        "soft_bias": float(np.mean(q - soft)) / scale,
        "abs_error": float(np.mean(np.abs(q - returns))) / scale,
        "twin_gap": float(np.mean(np.abs(q1 - q2))) / scale,
        "action_spread": float(np.mean(spreads)) / scale,
        "action_gap": float(np.mean(gaps)) / scale,
        "slope": float(np.mean(slope)) / scale,
    }


FIGURES = ("bias", "soft_bias", "abs_error", "twin_gap", "action_spread", "action_gap", "slope")


def summary(results: list[dict[str, Any]]) -> str:
    lines = [
        "| run | steps | return | " + " | ".join(FIGURES) + " |",
        "|---|---:|---:|" + "---:|" * len(FIGURES),
    ]
    for r in results:
        cells = " | ".join(f"{r[f]:+.3f}" for f in FIGURES)
        lines.append(f"| {r['run']} | {r['steps']} | {r['return']:.0f} | {cells} |")
    cells_of: dict[str, list[dict[str, Any]]] = {}
    for r in results:
        cells_of.setdefault(cell_and_seed(r["run"])[0], []).append(r)
    lines += [
        "",
        "Per cell, mean ± s.e.m. over its runs:",
        "",
        "| cell | runs | " + " | ".join(FIGURES) + " |",
        "|---|---:|" + "---|" * len(FIGURES),
    ]
    for cell, rows in cells_of.items():
        stats = " | ".join(
            "{:+.3f} ± {:.3f}".format(*mean_sem([r[f] for r in rows])) for f in FIGURES
        )
        lines.append(f"| {cell} | {len(rows)} | {stats} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("runs", nargs="+", type=Path, help="jose train run directories")
    parser.add_argument("--out", type=Path, default=OUT)
    parser.add_argument("--seed", type=int, default=0, help="seed of the probe actions")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)

    def measure(policy: Any) -> dict[str, Any]:
        return critic_figures(policy.agent, episode(policy), args.seed)

    results = measured_runs(args.runs, args.out, measure)
    given = sys.argv[1:] if argv is None else argv
    command = shlex.join(["python", "benchmarks/critic_at_policy_states.py", *given])
    text = (
        f"# What the critic sees along its policy's episode\n\n`{command}` "
        f"({time.strftime('%Y-%m-%d')}); figures divided by the episode's mean |G_t| "
        "(module docs of `benchmarks/critic_at_policy_states.py`).\n\n" + summary(results)
    )
    atomic_write_text(args.out / "summary.md", text)
    print(summary(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())

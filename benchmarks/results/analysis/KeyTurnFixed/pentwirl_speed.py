"""Is PenTwirl's opposite sign (switch transitions with the lower error) a speed effect?

Random play on PenTwirl (seed 1000, 3000 transitions, pink muscle noise and pink noise on
the shipped manifold's latent), the shipped pentwirl_rank15 model, K = 50 MC-dropout samples
(pooled.measure): the mean squared joint velocity of the switch and other transitions, and
OLS fits of log e on the switch label, without and with log mean(y'^2). Writes
pentwirl_speed.json beside this file (README.md, "the PenTwirl sign").

    nice -n 15 .venv/bin/python benchmarks/results/analysis/KeyTurnFixed/pentwirl_speed.py
"""

import json
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import statsmodels.api as sm
import torch

sys.path.insert(0, str(Path(__file__).parent))
import pooled

from jose_gym.analysis import collect_rollouts
from jose_gym.analysis.checkpoints import resolve_checkpoint
from jose_gym.body.mujoco_access import BodyLayout
from jose_gym.dynamics import load_dynamics

torch.set_num_threads(1)
env = gym.make("JoSE-PenTwirl-Muscles-v0")
layout = BodyLayout.from_env(env)
model = load_dynamics(
    resolve_checkpoint(None, "PenTwirl"),
    state_dim=layout.state_dim,
    target_dim=layout.target_dim,
    action_dim=layout.action_dim,
)
out = {}
for policy in ("pink", "latent"):
    r = collect_rollouts(
        env, steps=3000, policy=policy, seed=1000, dynamics=model, rank=15, layout=layout
    )
    d = pooled.measure(model, r)
    e, c, v = d["e"], d["c"], d["speed2"]
    X = sm.add_constant(np.column_stack([c.astype(float), np.log(v)]))
    fit = sm.OLS(np.log(e), X).fit()
    X0 = sm.add_constant(c.astype(float))
    fit0 = sm.OLS(np.log(e), X0).fit()
    out[policy] = {
        "n": int(e.size),
        "episodes": int(r.n_episodes),
        "switch_fraction": float(c.mean()),
        "e_switch": float(e[c].mean()),
        "e_no_switch": float(e[~c].mean()),
        "speed2_switch": float(v[c].mean()),
        "speed2_no_switch": float(v[~c].mean()),
        "median_speed2_switch": float(np.median(v[c])),
        "median_speed2_no_switch": float(np.median(v[~c])),
        "log_e_on_c": [float(fit0.params[1]), float(fit0.bse[1])],
        "log_e_on_c_given_log_speed2": [float(fit.params[1]), float(fit.bse[1])],
        "beta_log_speed2": float(fit.params[2]),
        "switch_steps_median": float(np.median(d["step"][c])),
        "no_switch_steps_median": float(np.median(d["step"][~c])),
    }
    print(policy, json.dumps(out[policy]), flush=True)
Path(__file__).with_name("pentwirl_speed.json").write_text(json.dumps(out, indent=1))

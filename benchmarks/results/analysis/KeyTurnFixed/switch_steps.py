"""When do the contact switches of a trained KeyTurnFixed policy happen? (README.md)

For each run named on the command line: its deterministic episode (seed 1000, as
``jose analyze ... --policy run --rollouts 1``), the steps whose transition has a fingertip
contact switch, the steps with the key past the goal (3.14 rad), and the mean squared joint
velocity of the switch and other transitions, and of the first 20 steps (reach and grasp)
against the rest. No dynamics model is involved. Writes switch_steps.json beside this file.

    nice -n 15 .venv/bin/python benchmarks/results/analysis/KeyTurnFixed/switch_steps.py \
        jose-s0 jose-s5 jose-s6 frechet-s4 frechet-s5 frechet-s6 raw-s5 raw-s6
"""

import json
import sys
from pathlib import Path

import numpy as np
import torch

import jose_gym  # noqa: F401  (registers the ids)
from jose_gym.analysis import collect_run_rollouts, load_run_policy

torch.set_num_threads(1)
R = Path("benchmarks/runs/manipulation/keyturn_fixed")
out = {}
for run in sys.argv[1:]:
    with load_run_policy(R / run, "KeyTurnFixed") as p:
        r = collect_run_rollouts(p, episodes=1, seed=1000)
    c = r.contact_switch
    key = r.next_states[:, 23]  # the key joint, the last of qpos
    speed2 = (r.targets.astype(float) ** 2).mean(1)
    out[run] = {
        "switch_steps": r.steps[c].tolist(),
        "solved_steps": int((key > 3.14).sum()),
        "first_solved_step": int(np.argmax(key > 3.14)) if (key > 3.14).any() else None,
        "speed2_switch": float(speed2[c].mean()),
        "speed2_noswitch": float(speed2[~c].mean()),
        "speed2_first20": float(speed2[:20].mean()),
        "speed2_rest": float(speed2[20:].mean()),
        "contact_count_by_step": r.contacts_before.sum(1)[::10].tolist(),
    }
    print(run, json.dumps(out[run]), flush=True)
Path(__file__).with_name("switch_steps.json").write_text(json.dumps(out, indent=1))

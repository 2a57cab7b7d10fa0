"""Ship the physics benchmark's main models as the pretrained manifolds of the MyoHand bodies.

The main model of ``benchmarks/manifold_physics.py`` for a body (branched pink-noise play,
full-rank ``G``, its top-15 row space as the manifold) is exactly what ``jose pretrain``
makes with the command written into the checkpoint: the same play (``collect_play_data`` with
the same seed and branches), the same split, seeds, initialisation and updates. That was
checked bitwise at a small size (state dicts and held-out NLL equal). This script
copies each model into ``jose_gym/pretrained/<name>.pt``. It gives the copy the metadata
``jose pretrain`` writes (task, layout, DoF names, NLLs, spectrum, the command) plus the
benchmark's figures for it, so no model is fitted twice.

Example:
    ``JOSE_PHYSICS_CACHE=... python benchmarks/ship_manifolds.py --bodies KeyTurn``
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path

import gymnasium as gym
import torch

import jose_gym
from jose_gym.body.mujoco_access import BodyLayout, dof_names, find_mujoco
from jose_gym.dynamics import evaluate_nll, load_dynamics, save_dynamics
from jose_gym.dynamics.fit_report import whitened_spectrum

sys.path.insert(0, str(Path(__file__).resolve().parent))
import manifold_physics as physics  # the benchmark beside this script

PRETRAINED = Path(jose_gym.__file__).resolve().parent / "pretrained"
NAMES = {
    "PenTwirl": "pentwirl_rank15",
    "Baoding": "baoding_rank15",
    "DieReorient": "diereorient_rank15",
    "KeyTurn": "keyturn_rank15",
    "Reorient8": "reorient_rank15",
    "HandReach": "handreach_rank15",
    "ObjHoldFixed": "objhold_rank15",  # the task is its own body's play env
}
MC_SAMPLES = 20  # as jose pretrain


def ship(body: str, result: dict) -> Path:
    """Copy ``body``'s main model (space A) with ``jose pretrain``'s metadata; returns the path."""
    args = result["args"]
    fit = result["fits"]["main-A"]
    model = load_dynamics(fit["path"]).eval()
    cfg = physics.FitConfig(
        space="A",
        play=fit["play"],
        updates=fit["updates"],
        dropout=fit["dropout"],
        lr=args["lr"],
        seed=args["seed"],
        rank=args["rank"],
        branches=fit["branches"],
        full=fit["input_matrix"] == "full",
        max_speed=fit.get("max_speed"),
    )
    assert fit["key"] == cfg.key(body), (fit["key"], cfg.key(body))
    data = physics.play_data(body, cfg.play, cfg.seed, cfg.branches, cfg.max_speed)
    _, held = data.split(physics.HELD_OUT, seed=cfg.seed)
    tensors = [torch.as_tensor(x) for x in (held.states, held.actions, held.targets)]
    task = f"JoSE-{body}-Muscles-v0"
    env = gym.make(task)
    layout = BodyLayout.from_env(env)
    names = dof_names(find_mujoco(env)[0], layout.dof_ids)
    env.close()
    command = [
        "jose", "pretrain", task, "--play-steps", str(cfg.play), "--branches", str(cfg.branches),
        "--rank", "full" if cfg.full else str(cfg.rank), "--train-steps", str(cfg.updates),
        "--lr", f"{cfg.lr:g}", "--lr-schedule", "linear", "--dropout", f"{cfg.dropout:g}",
        "--held-out", f"{physics.HELD_OUT:g}", "--seed", str(cfg.seed),
    ]  # fmt: skip
    if cfg.max_speed is not None:
        command += ["--max-speed", f"{cfg.max_speed:g}"]
    summary = physics.summarise(result)
    figures = {
        label: summary[key]
        for label, key in (
            ("learned", f"{fit['key']}|sym|A"),
            ("static", "static-loo|A"),
            ("random", "random|A"),
            ("oracle", "oracle|A"),
        )
    }
    metadata = {
        **model.checkpoint_metadata,
        "task": task,
        "requested_task": task,
        "actuators": "muscles",
        "actuator_ids": list(layout.actuator_ids),
        "dof_ids": list(layout.dof_ids),
        "dof_names": names,
        "play_steps": len(data),
        "play_dropped": data.dropped,
        "held_out_transitions": len(held),
        "held_out_nll": evaluate_nll(model, *tensors),
        "held_out_nll_mc_dropout": evaluate_nll(
            model, *tensors, n_samples=MC_SAMPLES, batch_size=256
        ),
        "spectrum": whitened_spectrum(model, tensors[0]).tolist(),
        "command": shlex.join(command),
        "made_by": (
            "benchmarks/manifold_physics.py (main model, space A), bitwise the model the command "
            "makes; copied by benchmarks/ship_manifolds.py"
        ),
        "manifold": "the top-15 row space of G(s), aligned (jose_gym.math.precoding."
        "aligned_top_subspace)",
        "physics_benchmark": {
            "command": result["command"],
            "date": result["date"],
            "states": result["states"],
            "figures": figures,
        },
        "jose_gym_version": jose_gym.__version__,
    }
    out = PRETRAINED / f"{NAMES[body]}.pt"
    return save_dynamics(model, out, metadata=json.loads(json.dumps(metadata, default=float)))


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--bodies", nargs="+", default=list(NAMES), choices=list(NAMES))
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    for body in args.bodies:
        result = json.loads((physics.RESULTS / f"{body}.json").read_text())
        path = ship(body, result)
        meta = load_dynamics(path).checkpoint_metadata
        learned = meta["physics_benchmark"]["figures"]["learned"]["dist"]
        print(
            f"{body}: {path} ({path.stat().st_size / 1e6:.1f} MB), held-out NLL "
            f"{meta['held_out_nll']:.2f}, distance to the LS reference {learned[0]:.3f} ± "
            f"{learned[1]:.3f}; {meta['command']}"
        )


if __name__ == "__main__":
    main()

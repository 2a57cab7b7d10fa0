"""Training throughput of JoSEPi against Stable-Baselines3's SAC (and sbx's): env steps per second.

The agents train on the same raw MyoHand task with the paper's settings (Table I: networks
[400, 300], batch 256, lr 3e-4, gamma 0.98, tau 0.02, buffer 300k, one gradient step per env
step, observation normalisation by ``VecNormalize``, no reward normalisation; JoSEPi adds its
dynamics model of the task's rank (``default_rank``, as ``jose train``: 15 on the MyoHand),
[400, 300], dropout 0.5, updated before SAC every round):

| name | agent |
|---|---|
| ``sac`` | Stable-Baselines3's ``SAC`` (PyTorch), from ``build_agent("sac", ...)`` |
| ``josepi`` | :class:`~jose_gym.agents.JoSEPi` (PyTorch) |
| ``josepi-overlap`` | JoSEPi with ``overlap_dynamics=True`` (``--overlap``) |
| ``sbx-sac`` | sbx's ``SAC`` (JAX, the stack of the official JoSE code; ``--sbx``) |

Each agent first fills its buffer past ``learning_starts`` and makes its first updates (for
``sbx-sac`` this is also where JAX compiles its update and action functions, so that no
compilation falls in a timed round), then rounds of ``--steps`` training steps alternate between
the agents in one process, so that all see the same machine load; the script prints every round,
the median env steps/s of each, and the ratios ``<agent> / sac`` and, with ``--sbx``,
``josepi / sbx-sac``.

``sbx-sac`` trains on its own copy of ``sac``'s env (``make_vec_env(task, "sac", seed=0)``, the
same ``VecNormalize``), with every setting read off the built Stable-Baselines3 ``SAC``: lr,
buffer size, ``learning_starts``, batch, tau, gamma, ``train_freq``, ``gradient_steps``,
``n_steps``, ``ent_coef="auto"`` (learned, from 1), target entropy ``-dim(action)`` (sbx's
``"auto"``, checked equal to SB3's), ``net_arch`` for actor and critic, two critics, ReLU, Adam
with its defaults. sbx's own SAC defaults that differ from Table I (tau 0.005, gamma 0.99,
buffer 1e6, ``learning_starts`` 100) are all overridden; those of its ``SACPolicy`` that could
differ from SB3's SAC are set explicitly to SB3's: ``layer_norm=False`` (no critic layer norm),
``dropout_rate=0.0`` (no DroQ dropout), ``n_critics=2``, ``policy_delay=1`` (actor and
temperature updated every gradient step, as SB3 does; the target every step too, SB3's
``target_update_interval=1``). What sbx does not allow to match:

- initialisation: flax ``Dense`` (LeCun-normal weights, zero biases) against torch's ``Linear``
  (Kaiming-uniform weights, uniform biases), so the two agents' learning curves differ;
- the order within a gradient step: SB3 updates the temperature first, then the critics, then
  the actor (with actions sampled before the critic step), then the target; sbx the critics,
  the target, the actor (sampling again) and the temperature from that actor's entropy. The same
  number of actor and critic passes a step, so the compute compared is the same;
- random streams (JAX keys against torch's generator), and sbx copies each sampled batch from
  the SB3 replay buffer (torch) to numpy and JAX arrays: part of its timed cost.

Threads: ``--threads`` sets torch's threads (``torch.set_num_threads``) and, with ``--sbx``,
JAX's CPU backend, before jax is first imported: ``PJRT_NPROC=<threads>``, the size of the PJRT
CPU client's intra-op pool (its ``tf_XLAEigen`` threads; by default one per core), and for one
thread also ``--xla_cpu_multi_thread_eigen=false`` in ``XLA_FLAGS`` (Eigen's kernels on the
calling thread). The often quoted ``XLA_FLAGS="--xla_cpu_multi_thread_eigen=false
intra_op_parallelism_threads=1"`` does not make jaxlib 0.10 single-threaded: on 2 cores an sbx
round still spread its XLA work evenly over two ``tf_XLAEigen`` threads
(``intra_op_parallelism_threads`` is no XLA flag: after a ``--`` flag the token is skipped,
alone it is read as a flags file name). With ``PJRT_NPROC=1`` one ``tf_XLAEigen`` thread does
the XLA work, handed to it by the PJRT thread that runs the executable, while the main thread
waits for the result: in /proc samples of a round (2 ms apart, on a loaded 2-core machine) one
thread was runnable in 72 to 83 %, two or three in the rest, the PJRT and pool threads among
them (hand-offs or some overlap; Stable-Baselines3's SAC: one thread in 96 %, never two). For a
strict single core, pin the whole run: ``taskset -c 0 python benchmarks/agent_throughput.py``.

Candidates: ``--candidate NAME`` (repeatable) adds JoSEPi with one of the settings of
:data:`CANDIDATES` as ``josepi-NAME``, in the same alternation, and prints its ratio to the
default ``josepi`` (of the medians, and the per-round median and range) beside its ratio to
``sac``: ``bits`` (``dropout_masks="bits"``: MC dropout masks from random bits, opt-in, another
random stream) and ``loop-adam`` (``fused_adam=False``, Stable-Baselines3's Adam loop).
``--cpu-time`` times each round by the process's CPU time (``time.process_time``) instead of
the wall clock, for a machine shared with other jobs: the ratios then compare the work each
agent does, not the share of the cores it got (it counts a worker thread's time too, so
``--overlap`` then shows the work, not the overlap's saving).

``--baseline-commit REF`` adds ``josepi@REF``: JoSEPi built by this checkout, then run by
the ``JoSEPi``, ``ManifoldActor`` and ``ControlAffineDynamics`` classes of commit ``REF``
(their modules read by ``git show``, loaded under other names, and swapped in as the objects'
classes), and prints ``josepi / josepi@REF``: the in-process ratio of changes made to those
three modules since ``REF``. It holds only while ``REF``'s classes can run objects that this
checkout built (the same attributes; true for ``a5d380e``, before issue 20 §4's savings).

Run: ``python benchmarks/agent_throughput.py --task PenTwirl --steps 300 --rounds 5 --overlap``
(``--overlap`` adds JoSEPi with ``overlap_dynamics=True``), and with sbx's SAC (needs
``make bench-deps``, requirements/sbx.txt):
``python benchmarks/agent_throughput.py --task PenTwirl --steps 300 --rounds 5 --overlap --sbx``.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import tempfile
import time
from datetime import date
from typing import Any

import torch
from stable_baselines3 import SAC
from stable_baselines3.common.vec_env import VecNormalize

from jose_gym.experiments.factory import build_agent, default_rank, make_vec_env

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from source_as_of import module_as_of  # the helper beside this script

SBX = "sbx-sac"

CANDIDATES: dict[str, dict[str, Any]] = {
    "bits": {"dropout_masks": "bits"},
    "loop-adam": {"fused_adam": False},
}
"""JoSEPi settings ``--candidate`` compares with the default, by name."""


_SWAPPED = {
    "agent": ("jose_gym/agents/josepi.py", "JoSEPi"),
    "actor": ("jose_gym/agents/manifold_actor.py", "ManifoldActor"),
    "dynamics": ("jose_gym/dynamics/network.py", "ControlAffineDynamics"),
}


def run_as_of(agent: Any, ref: str, folder: str) -> Any:
    """``agent`` (a JoSEPi) run by the classes of commit ``ref`` (module docs); returns it."""
    classes = {}
    tag = "".join(c if c.isalnum() else "_" for c in ref)
    for part, (path, name) in _SWAPPED.items():
        module = module_as_of(ref, path, folder, f"_baseline_{part}_{tag}")
        classes[part] = getattr(module, name)
    agent.__class__ = classes["agent"]
    agent.actor.__class__ = classes["actor"]
    agent.policy.dynamics.__class__ = classes["dynamics"]
    return agent


def _time_round(agent, steps: int, clock=time.perf_counter) -> float:
    start = clock()
    agent.learn(steps, reset_num_timesteps=False)
    return steps / (clock() - start)


def set_jax_threads(threads: int) -> str:
    """Give JAX's CPU backend ``threads`` threads (module docs); returns what was set.

    Raises:
        RuntimeError: jax is already imported, so the settings would not apply.
    """
    if "jax" in sys.modules:
        raise RuntimeError("jax is already imported: its thread settings would not apply")
    os.environ["PJRT_NPROC"] = str(threads)
    settings = f"PJRT_NPROC={threads}"
    if threads == 1:
        flags = os.environ.get("XLA_FLAGS", "").split()
        if not any(flag.startswith("--xla_cpu_multi_thread_eigen") for flag in flags):
            flags.append("--xla_cpu_multi_thread_eigen=false")
        os.environ["XLA_FLAGS"] = " ".join(flags)
        settings += f' XLA_FLAGS="{os.environ["XLA_FLAGS"]}"'
    return settings


def _require(condition: bool, what: str) -> None:
    if not condition:
        raise ValueError(f"sbx's SAC cannot match Stable-Baselines3's: {what}")


def build_sbx_sac(sac: SAC, env: VecNormalize, *, seed: int) -> Any:
    """sbx's ``SAC`` on ``env`` with the settings of the Stable-Baselines3 ``sac`` (module docs).

    Raises:
        SystemExit: sbx is not installed.
        ValueError: ``sac`` has a setting sbx's SAC does not have.
    """
    try:
        import flax.linen as nn
        from sbx import SAC as SbxSAC
    except ImportError as error:
        raise SystemExit(
            f"--sbx needs sbx-rl (requirements/sbx.txt): run `make bench-deps` ({error})"
        ) from error

    policy = sac.policy
    _require(sac.target_update_interval == 1, "target_update_interval != 1")
    _require(not sac.use_sde and sac.action_noise is None, "gSDE or action noise")
    _require(policy.activation_fn is torch.nn.ReLU, f"activation {policy.activation_fn}")
    _require(not policy.share_features_extractor, "shared features extractor")
    _require(
        policy.optimizer_class is torch.optim.Adam and not policy.optimizer_kwargs,
        f"optimizer {policy.optimizer_class.__name__}{policy.optimizer_kwargs}",
    )
    agent = SbxSAC(
        "MlpPolicy",
        env,
        learning_rate=sac.learning_rate,
        buffer_size=sac.buffer_size,
        learning_starts=sac.learning_starts,
        batch_size=sac.batch_size,
        tau=sac.tau,
        gamma=sac.gamma,
        train_freq=(sac.train_freq.frequency, sac.train_freq.unit.value),
        gradient_steps=sac.gradient_steps,
        n_steps=sac.n_steps,
        policy_delay=1,
        ent_coef=sac.ent_coef,
        target_entropy="auto",
        policy_kwargs={
            "net_arch": policy.net_arch,
            "n_critics": policy.critic_kwargs["n_critics"],
            "layer_norm": False,
            "dropout_rate": 0.0,
            "activation_fn": nn.relu,
        },
        seed=seed,
    )
    _require(
        float(agent.target_entropy) == sac.target_entropy,
        f"target entropy {agent.target_entropy} != {sac.target_entropy}",
    )
    return agent


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--task", default="PenTwirl")
    parser.add_argument("--steps", type=int, default=300, help="training steps per round")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--learning-starts", type=int, default=512)
    parser.add_argument(
        "--threads", type=int, default=1, help="torch threads, and JAX's with --sbx"
    )
    parser.add_argument(
        "--overlap", action="store_true", help="also JoSEPi with overlap_dynamics=True"
    )
    parser.add_argument(
        "--sbx", action="store_true", help="also sbx's SAC (JAX; needs `make bench-deps`)"
    )
    parser.add_argument(
        "--candidate",
        action="append",
        default=[],
        choices=sorted(CANDIDATES),
        help="also JoSEPi with this setting, as josepi-NAME, with its ratio to josepi",
    )
    parser.add_argument(
        "--baseline-commit",
        metavar="REF",
        help="also JoSEPi run by commit REF's classes, with the ratio josepi / josepi@REF",
    )
    parser.add_argument(
        "--cpu-time",
        action="store_true",
        help="time rounds by process CPU time, not the wall clock (a loaded machine)",
    )
    args = parser.parse_args()
    args.candidate = list(dict.fromkeys(args.candidate))  # each once
    torch.set_num_threads(args.threads)
    jax_threads = set_jax_threads(args.threads) if args.sbx else None

    # JoSEPi's rank as `jose train` picks it: 15 on the MyoHand, 3 on MuscleFinger
    rank = {"rank": default_rank(args.task)}
    configs = {"sac": ("sac", {}), "josepi": ("josepi", rank)}
    if args.overlap:
        configs["josepi-overlap"] = ("josepi", {**rank, "overlap_dynamics": True})
    for name in args.candidate:
        configs[f"josepi-{name}"] = ("josepi", {**rank, **CANDIDATES[name]})
    baseline = None if args.baseline_commit is None else f"josepi@{args.baseline_commit}"
    if baseline is not None:
        configs[baseline] = ("josepi", rank)
    folder = tempfile.TemporaryDirectory()
    agents = {}
    for name, (algo, extra) in configs.items():
        env = make_vec_env(args.task, algo, seed=0)
        agent = build_agent(algo, env, seed=0, learning_starts=args.learning_starts, **extra)
        if name == baseline:
            agent = run_as_of(agent, args.baseline_commit, folder.name)
        agent.learn(args.learning_starts + 10)  # fill the buffer, first updates
        agents[name] = agent
    if args.sbx:
        agent = build_sbx_sac(agents["sac"], make_vec_env(args.task, "sac", seed=0), seed=0)
        agent.learn(args.learning_starts + 10)  # fill the buffer, first updates: JIT compiles
        agents[SBX] = agent

    clock = time.process_time if args.cpu_time else time.perf_counter
    rates: dict[str, list[float]] = {algo: [] for algo in agents}
    for round_index in range(args.rounds):
        for algo, agent in agents.items():
            rate = _time_round(agent, args.steps, clock)
            rates[algo].append(rate)
            print(f"round {round_index}: {algo:16s} {rate:6.1f} env steps/s", flush=True)

    median = {algo: statistics.median(values) for algo, values in rates.items()}
    print(
        f"\n{date.today()} {platform.processor() or platform.machine()}, "
        f"{torch.get_num_threads()} torch thread(s), task {args.task}, "
        f"{args.rounds} rounds x {args.steps} steps"
        + (", timed by process CPU time" if args.cpu_time else "")
    )
    if jax_threads is not None:
        import jax
        import sbx

        print(f"sbx {sbx.__version__}, jax {jax.__version__} on CPU: {jax_threads}")
    for algo, value in median.items():
        print(f"median {algo:16s} {value:6.1f} env steps/s")
    pairs = [(algo, "sac") for algo in median if algo != "sac"]
    pairs += [(f"josepi-{name}", "josepi") for name in args.candidate]
    if baseline is not None:
        pairs.append(("josepi", baseline))
    if SBX in median:
        pairs += [(algo, SBX) for algo in median if algo.startswith("josepi")]
    print("ratios: of the medians; then the median and range of the per-round ratios (each")
    print("round's agents run back to back, so a ratio within a round sees one machine load)")
    for algo, base in pairs:
        per_round = [a / b for a, b in zip(rates[algo], rates[base], strict=True)]
        print(
            f"ratio {algo} / {base} = {median[algo] / median[base]:.3f}; per round "
            f"{statistics.median(per_round):.3f} ({min(per_round):.3f}..{max(per_round):.3f})"
        )


if __name__ == "__main__":
    main()

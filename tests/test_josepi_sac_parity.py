"""JoSEPi.train keeps a copy of Stable-Baselines3's SAC.train: these tests fail when it drifts.

With a frozen, dropout-free manifold (``learn_dynamics=False, thompson=False``) JoSEPi's
update is SAC's on the same actor, so one call of :meth:`JoSEPi.train` must leave the agent
exactly where ``SAC.train`` (the installed one, run on the same agent, batches and seeds)
leaves it. A second test pins the token stream of ``SAC.train``'s source, so that any change
in a new Stable-Baselines3 release, tested here or not, sends the maintainer to re-read it.
"""

from __future__ import annotations

import hashlib
import inspect
import io
import tokenize

import pytest
import stable_baselines3
import torch
from stable_baselines3 import SAC
from stable_baselines3.common.logger import configure

import jose_gym  # noqa: F401  (registers the ids)
from jose_gym.agents import JoSEPi

pytestmark = pytest.mark.usefixtures("one_torch_thread")

SAC_TRAIN_CHECKED = ("2.9.2", "2e8023198596c7ddda655210e58be10c98c55993c35171b9baa2868b43e85e85")
"""Stable-Baselines3 version whose ``SAC.train`` JoSEPi.train was last compared with, and the
hash of that method's tokens (:func:`source_tokens_hash`)."""

GRADIENT_STEPS = 3
SAC_KEYS = ("train/ent_coef", "train/actor_loss", "train/critic_loss", "train/ent_coef_loss")


def source_tokens_hash(function) -> str:
    """SHA-256 of a function's tokens: comments, blank lines and line breaks do not count."""
    source = inspect.getsource(function)
    skip = {tokenize.COMMENT, tokenize.NL}
    tokens = tokenize.generate_tokens(io.StringIO(source).readline)
    text = "\x00".join(
        f"{tokenize.tok_name[t.type]}:{t.string}" for t in tokens if t.type not in skip
    )
    return hashlib.sha256(text.encode()).hexdigest()


@pytest.fixture(scope="session")
def frozen_agent(finger_josepi):
    """Builds a small JoSEPi whose manifold is a fixed map (no dynamics update, no MC
    dropout): ``frozen_agent(**overrides)``."""

    def build(**overrides) -> JoSEPi:
        agent = finger_josepi(learn_dynamics=False, thompson=False, **overrides)
        agent.set_logger(configure(None, []))
        return agent

    return build


@pytest.fixture(scope="module")
def batches(frozen_agent):
    """Replay batches of a short rollout of the finger (random muscle commands, no training)."""
    agent = frozen_agent()
    agent.learn(agent.learning_starts)
    torch.manual_seed(1)
    return [agent.replay_buffer.sample(agent.batch_size) for _ in range(GRADIENT_STEPS)]


def train_state(agent: JoSEPi, train, batches) -> dict[str, torch.Tensor | float | None]:
    """Run ``train(agent, ...)`` on the given batches and seeds; what it changed, by name."""
    remaining = iter(batches)
    agent.replay_buffer.sample = lambda *args, **kwargs: next(remaining)
    torch.manual_seed(7)
    train(agent, GRADIENT_STEPS, agent.batch_size)
    state = {f"policy.{k}": v.clone() for k, v in agent.policy.state_dict().items()}
    if getattr(agent, "log_ent_coef", None) is not None:
        state["log_ent_coef"] = agent.log_ent_coef.detach().clone()
    logged = agent.logger.name_to_value
    state.update({key: logged.get(key) for key in SAC_KEYS})
    return state


@pytest.mark.parametrize(
    ("n_step", "ent_coef"),
    [(False, "auto"), (True, "auto"), (False, 0.05)],
    ids=["one-step", "n-step-discounts", "fixed-entropy-coefficient"],
)
def test_one_round_of_josepi_train_equals_sac_train_on_a_frozen_manifold(
    batches, frozen_agent, n_step, ent_coef
):
    if n_step:  # an n-step buffer's per-sample discounts (gamma ** n, less where episodes end)
        generator = torch.Generator().manual_seed(2)
        batches = [
            b._replace(discounts=0.5 + 0.5 * torch.rand(b.rewards.shape, generator=generator))
            for b in batches
        ]
    ours = train_state(frozen_agent(ent_coef=ent_coef), JoSEPi.train, batches)
    theirs = train_state(frozen_agent(ent_coef=ent_coef), SAC.train, batches)
    assert ours.keys() == theirs.keys()
    drifted = [
        key
        for key in ours
        if not (
            torch.equal(ours[key], theirs[key])
            if isinstance(ours[key], torch.Tensor)
            else ours[key] is theirs[key] is None or ours[key] == pytest.approx(theirs[key])
        )
    ]
    assert not drifted, (
        f"JoSEPi.train no longer does what stable_baselines3 {stable_baselines3.__version__}'s "
        f"SAC.train does on a frozen manifold ({len(drifted)} entries differ, first "
        f"{', '.join(drifted[:4])}): read SAC.train "
        "and bring the copy in jose_gym/agents/josepi.py in step with it."
    )


def test_sac_train_is_the_version_josepi_train_was_compared_with():
    version, expected = SAC_TRAIN_CHECKED
    found = source_tokens_hash(SAC.train)
    assert found == expected, (
        f"stable_baselines3 {stable_baselines3.__version__} changed SAC.train since {version}, "
        "the version JoSEPi.train (jose_gym/agents/josepi.py) copies: read the new SAC.train, "
        "bring JoSEPi.train in step with it (test_one_round_of_josepi_train_equals_sac_train_"
        "on_a_frozen_manifold checks the behaviour it can), then record "
        f"({stable_baselines3.__version__!r}, {found!r}) in SAC_TRAIN_CHECKED "
        "(tests/test_josepi_sac_parity.py) and the version in JoSEPi.train's docstring."
    )

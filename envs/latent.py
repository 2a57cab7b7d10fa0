"""Entry point of the latent ``JoSE-<name>-v0`` ids: the raw task on a latent action map.

A latent id's env is an env in its own right, a :class:`LatentTaskEnv`: ``env.unwrapped`` is
that latent task (``env.unwrapped.action_space`` is the latent box), not the MuJoCo env of
the raw task below it, which is ``env.unwrapped.raw_env``. Every other attribute of the raw
env reads and writes through ``env.unwrapped`` as before (``env.unwrapped.model``,
``.data``, ``.dt``). Libraries that build their action space from ``env.unwrapped``, such as
tianshou's ``DummyVectorEnv``, then act in the latent space like those that read
``env.action_space``. A :class:`~jose_gym.JoSEActionWrapper` put around an env by hand stays
an ordinary wrapper (its ``unwrapped`` is the env inside); wrap it in :class:`LatentTaskEnv`
to make it a latent task the same way.
"""

from __future__ import annotations

import dataclasses
import difflib
import inspect
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.envs.registration import EnvSpec, load_env_creator

from jose_gym.body.finite_difference import actuator_env
from jose_gym.envs.keywords import GYMNASIUM_MAKE_KEYWORDS, check_keywords, env_keywords
from jose_gym.manifold.config import unknown_setting_error

__all__ = [
    "NEW_MODEL_SETTINGS",
    "ONLINE_LEARNING_SETTINGS",
    "SUBSPACES",
    "LatentTaskEnv",
    "make_latent_env",
    "pretrained_settings",
    "raw_task_env",
    "resolve_manifold_settings",
    "uses_shipped_manifold",
]


class LatentTaskEnv(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """A raw task driven through a latent action wrapper, as an env in its own right.

    The env of every latent id (:func:`make_latent_env`). It steps, resets and renders its
    ``action_env`` (a :class:`~jose_gym.JoSEActionWrapper` or
    :class:`~jose_gym.baselines.static_subspace.StaticSubspaceActionWrapper` around the raw
    task) unchanged, and differs from an ordinary wrapper in one convention: its
    :attr:`unwrapped` is itself, so ``env.unwrapped.action_space`` is the latent box and
    ``env.unwrapped.spec`` the latent id's spec. The raw task's own env is :attr:`raw_env`.
    Any attribute that this env lacks is read from :attr:`raw_env`, and setting one that
    :attr:`raw_env` has sets it there, so ``env.unwrapped.model``, ``.data``, ``.dt`` or a
    task's own settings work as they do on the raw id. The wrapper's own attributes are
    reached as from any Gymnasium wrapper, ``env.get_wrapper_attr("manifold")``.

    Args:
        action_env: The latent action wrapper around the raw task.

    Example:
        >>> import gymnasium as gym, jose_gym
        >>> env = gym.make("JoSE-MuscleFinger-v0", seed=0)
        >>> env.unwrapped.action_space.shape, env.unwrapped.raw_env.action_space.shape
        ((3,), (7,))
        >>> env.unwrapped.model.nu, type(env.unwrapped.raw_env).__name__
        (7, 'MuscleFingerReachEnv')
    """

    _forwarding = False  # set once __init__ has made this env's own attributes

    def __init__(self, action_env: gym.Env) -> None:
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.Wrapper.__init__(self, action_env)
        self._task_spec: EnvSpec | None = None
        self._forwarding = True

    @property
    def unwrapped(self) -> LatentTaskEnv:
        """This env: the latent task is the bottom of its chain as far as Gymnasium looks."""
        return self

    @property
    def raw_env(self) -> gym.Env:
        """The raw task's own env below the action wrapper (its action: the raw commands)."""
        return self.env.unwrapped

    @property
    def spec(self) -> EnvSpec | None:
        """The latent id's spec, as ``gymnasium.make`` sets it on ``env.unwrapped``."""
        return self._task_spec if self._task_spec is not None else super().spec

    @spec.setter
    def spec(self, value: EnvSpec | None) -> None:
        self._task_spec = value

    @property
    def _np_random(self) -> np.random.Generator | None:
        """The raw env's generator, which ``reset(seed=...)`` seeds (as Gymnasium's
        ``check_env`` reads it from ``env.unwrapped``)."""
        return self.raw_env._np_random

    @_np_random.setter
    def _np_random(self, value: np.random.Generator | None) -> None:
        self.raw_env._np_random = value

    def __getattr__(self, name: str) -> Any:
        """Read an attribute this env lacks from :attr:`raw_env`."""
        if name.startswith("__") or "env" not in vars(self):  # copying or unpickling
            raise AttributeError(name)
        raw = self.env.unwrapped
        try:
            return getattr(raw, name)
        except AttributeError:
            raise AttributeError(
                f"{type(self).__name__} has no attribute {name!r}, nor has its raw env "
                f"{type(raw).__name__}; an attribute of a wrapper in between is "
                f"env.get_wrapper_attr({name!r})"
            ) from None

    def __setattr__(self, name: str, value: Any) -> None:
        """Set an attribute of :attr:`raw_env` there; any other on this env."""
        own = name in vars(self) or any(name in vars(cls) for cls in type(self).__mro__)
        if self._forwarding and not own and hasattr(self.env.unwrapped, name):
            setattr(self.env.unwrapped, name, value)
        else:
            super().__setattr__(name, value)


def raw_task_env(env: gym.Env) -> gym.Env:
    """The bare env of ``env``'s task whose action is the raw actuator commands.

    ``env.unwrapped.raw_env`` for a latent id (a :class:`LatentTaskEnv`), ``env.unwrapped``
    for a raw id or an env with an action wrapper put around it by hand: the env to read the
    raw action space from, or to hand to code that acts on the actuators themselves.

    Example:
        >>> import gymnasium as gym, jose_gym
        >>> latent = gym.make("JoSE-MuscleFinger-v0", seed=0)
        >>> raw = gym.make("JoSE-MuscleFinger-Muscles-v0")
        >>> raw_task_env(latent).action_space.shape, raw_task_env(raw) is raw.unwrapped
        ((7,), True)
    """
    return actuator_env(env)


SUBSPACES = ("state", "frechet", "pca")
"""What a latent id's ``subspace=`` acts on: ``"state"`` (default), the state-dependent JoSE
manifold ``theta(s)``; ``"frechet"`` and ``"pca"``, a static subspace shipped beside the body's
manifold (:data:`jose_gym.pretrained.STATIC_SUBSPACES`) through the same latent map, the
controls of the learning comparison."""


def make_latent_env(
    raw_id: str,
    pretrained_name: str | None = None,
    *,
    pretrained: bool | None = None,
    subspace: str = "state",
    **kwargs: Any,
) -> gym.Env:
    """Make the raw task ``raw_id`` on the latent action of :class:`jose_gym.JoSEActionWrapper`.

    By default a latent id acts on the manifold that ships for its task's body
    (``pretrained_name``, set by the registration; :mod:`jose_gym.pretrained`), frozen and
    deterministic: ``learn=False`` and ``thompson="off"`` unless given. Why: measured on the
    simulator (``JoSE-PenTwirl-v0``; the table in ``docs/guide/tasks.md``), a manifold learned
    online from scratch does worse than a random subspace for its first 10k steps (its share of
    a per-state oracle's gain over a random subspace: -0.15 at step 0, -0.08 at 10k, 0.16 at
    30k), while the shipped model reaches 0.98 at step 0; fine-tuning the shipped model online
    kept 0.97-1.01, no gain on the healthy body, at the cost of speed and determinism. On
    KeyTurnFixed to 300k steps, from scratch reached 0.80 and fine-tuning moved the shipped
    model from 0.96 to 0.91-0.95 (``benchmarks/online_manifold_physics.py``). Where the body is
    not the one the manifold was fitted on (``JoSE-ReafKeyTurnFixed-v0``, a tendon transfer),
    fine-tuning (``learn=True``) raised it from 0.78 to 0.93 in 100k steps of random latents.
    :func:`resolve_manifold_settings` is the one resolution of ``pretrained`` (shared with
    :func:`jose_gym.wrappers.vector.make_jose_vector_env`):

    - ``pretrained=None`` (default): the shipped manifold where one ships and no
      ``dynamics=PATH`` is given; else (``dynamics=PATH``, or a task with no shipped
      manifold, such as the Adroit ids) what ``pretrained=False`` gives.
    - ``pretrained=True``: the shipped manifold (an error where none ships);
      ``learn=True`` fine-tunes it online, ``thompson="step"`` samples it by MC dropout.
    - ``pretrained=False``: a new model learned online from scratch (the
      :class:`~jose_gym.manifold.ManifoldConfig` defaults), or the checkpoint
      ``dynamics=PATH``.

    With the shipped manifold, the settings of a new model (:data:`NEW_MODEL_SETTINGS`,
    ``dofs``, other ``actuators``) are an error that names the fix, ``pretrained=False``, and
    so are online learning's (:data:`ONLINE_LEARNING_SETTINGS`) unless ``learn`` is given.
    ``rank`` (any ``k`` up to the body's DoFs, ``None`` or ``"auto"``: the shipped models are
    full rank, so the manifold is their top-``k`` row space), ``seed``, ``learn``,
    ``thompson``, ``basis``, ``latent_scale``, ``device`` and ``precoder_every`` work as
    with any model.

    ``subspace="frechet"`` (or ``"pca"``) acts instead on one fixed subspace shipped beside
    that manifold (its Fréchet mean over play states, or the play's principal directions)
    through the same map
    (:class:`~jose_gym.baselines.static_subspace.StaticSubspaceActionWrapper`): the same
    latent box and squash, without the state dependence.

    Keyword arguments that :class:`~jose_gym.JoSEActionWrapper` accepts (the fields of
    :class:`~jose_gym.manifold.ManifoldConfig` such as ``rank``, ``learn``, ``thompson``, and
    ``dynamics``, ``actuators``, ``dofs``) configure the wrapper; the others go to the raw
    env. The raw env is made without its time limit: the latent id carries the episode length
    (``gymnasium.make`` puts the ``TimeLimit`` outside the wrapper).

    Args:
        raw_id: A raw id, e.g. ``"JoSE-PenTwirl-Muscles-v0"``.
        pretrained_name: The shipped checkpoint of the task's body (from the registration).
        pretrained: ``True``: act on that checkpoint; ``False``: not (a new model, or
            ``dynamics``); ``None``: that checkpoint where one ships and no ``dynamics`` is
            given.
        subspace: ``"state"`` (the manifold ``theta(s)``), ``"frechet"`` or ``"pca"``
            (:data:`SUBSPACES`).
        **kwargs: Wrapper and env keyword arguments, as given to ``gymnasium.make``.

    Returns:
        The latent env, a :class:`LatentTaskEnv` around the wrapper (its ``unwrapped`` is the
        latent task; the raw task's env is ``env.unwrapped.raw_env``).

    Raises:
        ValueError: If ``pretrained=True`` (or a static ``subspace``) but no manifold ships
            for the task, ``subspace`` is unknown, or a static ``subspace`` is given
            ``pretrained=False``.
        DynamicsCheckpointError: If the ``dynamics`` checkpoint is unreadable, damaged or
            made for another body: its metadata names a task outside
            :func:`~jose_gym.envs.registration.same_body_ids` of ``raw_id`` (to transfer a
            model on purpose, wrap the raw env yourself: ``JoSEActionWrapper(env,
            dynamics=PATH)`` checks only the sizes), or its sizes differ.
        TypeError: If a keyword is neither the wrapper's nor one the raw env accepts
            (:func:`jose_gym.envs.keywords.env_keywords`: a typo that MyoSuite's envs would
            swallow); the message names the nearest valid keyword of either. If a setting
            does not apply to the shipped manifold (see above), or ``pretrained=True`` comes
            with ``dynamics``. Also if ``dynamics`` is a model object: ``gymnasium.make``
            records its kwargs in ``env.spec``, which must stay rebuildable; save the model
            and pass its path.

    Example:
        >>> import gymnasium as gym, jose_gym
        >>> env = gym.make("JoSE-MuscleFinger-v0", seed=0)  # the shipped manifold, frozen
        >>> env.action_space.shape, env.get_wrapper_attr("config").learn
        ((3,), False)
        >>> type(env.unwrapped.raw_env).__name__, env.get_wrapper_attr("latent_dim")
        ('MuscleFingerReachEnv', 3)
        >>> online = gym.make("JoSE-MuscleFinger-v0", pretrained=False, hidden_sizes=(32, 32))
        >>> online.get_wrapper_attr("config").learn
        True
    """
    from jose_gym.manifold import ManifoldConfig
    from jose_gym.wrappers.action import JoSEActionWrapper

    if subspace not in SUBSPACES:
        raise ValueError(f"unknown subspace {subspace!r}; use one of {', '.join(SUBSPACES)}")
    if subspace != "state":
        if pretrained is False:
            raise ValueError(
                f"subspace={subspace!r} acts on a basis shipped beside the task's manifold: "
                "drop pretrained=False"
            )
        return _static_subspace_env(raw_id, pretrained_name, subspace, kwargs)
    user_dynamics = kwargs.get("dynamics")
    kwargs = resolve_manifold_settings(raw_id, pretrained_name, pretrained, kwargs)

    accepted = set(inspect.signature(JoSEActionWrapper).parameters) - {"env", "settings"}
    accepted |= set(ManifoldConfig.names())
    wrapper_kwargs = {name: kwargs.pop(name) for name in list(kwargs) if name in accepted}
    env_accepts = _env_keywords(gym.spec(raw_id))
    if env_accepts is not None:  # the rest must be the raw env's own keywords
        check_keywords(
            kwargs,
            env_accepts,
            _latent_id(raw_id),
            hints=_hints(accepted),
            takes=f"it takes the JoSE wrapper's settings and {raw_id}'s keywords",
        )
    else:  # an env whose keywords cannot be read: refuse only a wrapper setting's typo
        for name in kwargs:
            if difflib.get_close_matches(name, sorted(accepted), n=1, cutoff=0.75):
                raise unknown_setting_error(name, sorted(accepted), "JoSE manifold setting")
    if (
        user_dynamics is not None
        and not isinstance(user_dynamics, str | bytes)
        and not hasattr(user_dynamics, "__fspath__")
    ):
        raise TypeError(
            "gymnasium.make records its keyword arguments in env.spec, so dynamics= must be a "
            "checkpoint path here: save the model with jose_gym.dynamics.save_dynamics and "
            "pass the path, or wrap the raw env yourself: JoSEActionWrapper(env, dynamics=model)"
        )
    if user_dynamics is not None:
        _check_checkpoint_task(user_dynamics, raw_id)
    spec = dataclasses.replace(gym.spec(raw_id), max_episode_steps=None)
    env = gym.make(spec, disable_env_checker=True, **kwargs)
    return LatentTaskEnv(JoSEActionWrapper(env, **wrapper_kwargs))


def _static_subspace_env(
    raw_id: str, pretrained_name: str | None, subspace: str, kwargs: dict[str, Any]
) -> gym.Env:
    """The raw task on the static ``subspace`` shipped beside its body's manifold."""
    from jose_gym.baselines.static_subspace import StaticSubspaceActionWrapper
    from jose_gym.pretrained import load_static_basis

    if pretrained_name is None:
        raise ValueError(
            f"no pretrained manifold, and so no {subspace} subspace, ships for {raw_id}"
        )
    if kwargs.get("dynamics") is not None:
        raise TypeError(f"subspace={subspace!r} acts on a shipped basis: drop dynamics=")
    kwargs = {k: v for k, v in kwargs.items() if k not in ("learn", "thompson")}
    basis = load_static_basis(pretrained_name, subspace)
    rank = kwargs.pop("rank", basis.shape[1])
    if rank != basis.shape[1]:
        raise ValueError(
            f"the shipped {subspace} subspace of {pretrained_name} has k = {basis.shape[1]}, "
            f"not rank={rank}"
        )
    scale = kwargs.pop("latent_scale", None)
    env_accepts = _env_keywords(gym.spec(raw_id))
    if env_accepts is not None:
        check_keywords(
            kwargs,
            env_accepts,
            _latent_id(raw_id),
            hints=_hints({"rank", "latent_scale"}),
            takes=f"with subspace={subspace!r} it takes rank, latent_scale and {raw_id}'s keywords",
        )
    spec = dataclasses.replace(gym.spec(raw_id), max_episode_steps=None)
    env = gym.make(spec, disable_env_checker=True, **kwargs)
    return LatentTaskEnv(StaticSubspaceActionWrapper(env, basis, latent_scale=scale))


NEW_MODEL_SETTINGS = ("hidden_sizes", "dropout")
"""The :class:`~jose_gym.manifold.ManifoldConfig` fields that shape a new model's network and
so cannot apply to a shipped one (nor to any checkpoint): with the shipped manifold they are an
error (:func:`resolve_manifold_settings`)."""

ONLINE_LEARNING_SETTINGS = (
    "buffer_size",
    "learning_starts",
    "train_every",
    "gradient_steps",
    "batch_size",
    "lr",
)
"""The :class:`~jose_gym.manifold.ManifoldConfig` fields of online learning: with the shipped
manifold, frozen by default, they need ``learn`` given (``learn=True`` fine-tunes it)."""


def uses_shipped_manifold(
    pretrained: bool | None, pretrained_name: str | None, settings: Mapping[str, Any]
) -> bool:
    """Whether a latent env acts on its body's shipped manifold: the meaning of ``pretrained``.

    ``True`` acts on it, ``False`` does not (a new model, or ``settings["dynamics"]``), and
    ``None`` (the default of the latent ids) acts on it where one ships (``pretrained_name``)
    and ``settings`` gives no ``dynamics``.

    Raises:
        TypeError: If ``pretrained`` is not ``True``, ``False`` or ``None``.

    Example:
        >>> uses_shipped_manifold(None, "pentwirl_rank15", {})
        True
        >>> uses_shipped_manifold(None, "pentwirl_rank15", {"dynamics": "mine.pt"})
        False
        >>> uses_shipped_manifold(None, None, {})  # no manifold ships (the Adroit ids)
        False
        >>> uses_shipped_manifold(False, "pentwirl_rank15", {})
        False
    """
    if pretrained is not None and not isinstance(pretrained, bool | np.bool_):
        raise TypeError(f"pretrained must be True, False or None, got {pretrained!r}")
    if pretrained is None:
        return pretrained_name is not None and settings.get("dynamics") is None
    return bool(pretrained)


def resolve_manifold_settings(
    raw_id: str,
    pretrained_name: str | None,
    pretrained: bool | None,
    settings: Mapping[str, Any],
) -> dict[str, Any]:
    """``settings`` of a latent env of ``raw_id``, with ``pretrained`` resolved.

    The one resolution of ``pretrained`` for :func:`make_latent_env` and
    :func:`jose_gym.wrappers.vector.make_jose_vector_env`: where the env acts on the shipped
    manifold (:func:`uses_shipped_manifold`), :func:`pretrained_settings` after checking that
    every setting applies to it; otherwise ``settings`` unchanged.

    Args:
        raw_id: The task's raw id.
        pretrained_name: The shipped checkpoint of the task's body, ``None`` if none ships.
        pretrained: ``True``, ``False`` or ``None`` (:func:`uses_shipped_manifold`).
        settings: The wrapper's keyword arguments (the env's may be among them).

    Returns:
        A new dict of the settings.

    Raises:
        TypeError: With the shipped manifold, for a setting of a new model
            (:data:`NEW_MODEL_SETTINGS`, ``dofs``, ``actuators`` other than ``"muscles"``)
            or of online learning (:data:`ONLINE_LEARNING_SETTINGS`) without ``learn``; the
            message names the fix. Also as :func:`pretrained_settings`.
        ValueError: As :func:`pretrained_settings`.

    Example:
        >>> resolve_manifold_settings(
        ...     "JoSE-PenTwirl-Muscles-v0", "pentwirl_rank15", None, {"rank": 8}
        ... )["learn"]
        False
        >>> resolve_manifold_settings("JoSE-PenTwirl-Muscles-v0", "pentwirl_rank15", False, {})
        {}
        >>> resolve_manifold_settings(
        ...     "JoSE-PenTwirl-Muscles-v0", "pentwirl_rank15", None, {"hidden_sizes": (32,)}
        ... )  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        TypeError: JoSE-PenTwirl-v0 acts on its shipped manifold pentwirl_rank15 by default, ...
    """
    if not uses_shipped_manifold(pretrained, pretrained_name, settings):
        return dict(settings)
    if pretrained_name is not None:
        _check_shipped_settings(raw_id, pretrained_name, pretrained, settings)
    return pretrained_settings(raw_id, pretrained_name, settings)


def _check_shipped_settings(
    raw_id: str, name: str, pretrained: bool | None, settings: Mapping[str, Any]
) -> None:
    """Refuse settings that would be ignored, or cannot fit, with the shipped manifold."""
    how = "by default" if pretrained is None else "with pretrained=True"
    where = f"{_latent_id(raw_id)} acts on its shipped manifold {name} {how}"
    scratch = "pass pretrained=False to learn a new model from scratch"
    new_model = [key for key in NEW_MODEL_SETTINGS if key in settings]
    if settings.get("dofs") is not None:
        new_model.append("dofs")
    if settings.get("actuators", "muscles") != "muscles":
        new_model.append("actuators")
    if new_model:
        raise TypeError(
            f"{where}, which {', '.join(new_model)} cannot apply to (they set a new model's "
            f"network or body layout): {scratch}"
        )
    online = [key for key in ONLINE_LEARNING_SETTINGS if key in settings]
    if online and "learn" not in settings:
        raise TypeError(
            f"{where}, frozen (learn=False), so {', '.join(online)} (online learning's "
            f"settings) would do nothing: pass learn=True to fine-tune the shipped model "
            f"online, or {scratch}"
        )


def pretrained_settings(
    raw_id: str, pretrained_name: str | None, kwargs: Mapping[str, Any]
) -> dict[str, Any]:
    """``kwargs`` for acting on the shipped manifold ``pretrained_name`` of ``raw_id``'s body.

    Frozen and deterministic (``learn=False``, ``thompson="off"``) unless ``kwargs`` says
    otherwise, with ``dynamics`` set to the shipped checkpoint: what the shipped manifold
    means for :func:`make_latent_env` and
    :func:`jose_gym.wrappers.vector.make_jose_vector_env`, both through
    :func:`resolve_manifold_settings` (which also checks that the settings apply to it).

    Raises:
        TypeError: If ``kwargs`` also gives a ``dynamics``.
        ValueError: If no manifold ships for the task (``pretrained_name`` is ``None``).

    Example:
        >>> settings = pretrained_settings("JoSE-PenTwirl-Muscles-v0", "pentwirl_rank15", {})
        >>> settings["learn"], settings["thompson"], settings["dynamics"].endswith(".pt")
        (False, 'off', True)
    """
    from jose_gym.pretrained import pretrained_path

    if kwargs.get("dynamics") is not None:
        raise TypeError("pass pretrained=True or dynamics=PATH, not both")
    if pretrained_name is None:
        raise ValueError(
            f"no pretrained manifold ships for {raw_id}; train one (jose pretrain {raw_id}) "
            "and pass dynamics=PATH"
        )
    return {
        "learn": False,
        "thompson": "off",
        **kwargs,
        "dynamics": str(pretrained_path(pretrained_name)),
    }


def _check_checkpoint_task(dynamics: Any, raw_id: str) -> None:
    """Refuse a checkpoint whose metadata names a task of another body (before the env is
    built); the wrapper then loads it and checks its sizes."""
    from jose_gym.dynamics import load_dynamics
    from jose_gym.envs.registration import same_body_ids

    load_dynamics(dynamics, task=same_body_ids(raw_id))


def _env_keywords(spec: EnvSpec) -> frozenset[str] | None:
    """Keyword names the env of ``spec`` accepts (:func:`jose_gym.envs.keywords.env_keywords`,
    and ``render_mode``, which ``gymnasium.make`` may pass); ``None``: unknown."""
    creator = spec.entry_point if callable(spec.entry_point) else load_env_creator(spec.entry_point)
    names = env_keywords(creator)
    return None if names is None else names | {"render_mode"}


def _latent_id(raw_id: str) -> str:
    """The latent id of ``raw_id`` (for an error message)."""
    suffix = "-Muscles-v0"
    return raw_id.removesuffix(suffix) + "-v0" if raw_id.endswith(suffix) else raw_id


def _hints(wrapper_keywords: set[str]) -> set[str]:
    """Names a typo of a latent id's keyword may be of besides the raw env's."""
    return wrapper_keywords | {"pretrained", *GYMNASIUM_MAKE_KEYWORDS}

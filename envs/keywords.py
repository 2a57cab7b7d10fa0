"""The keyword arguments a JoSE env accepts, and the error for any other, naming the nearest.

``gymnasium.make(id, **kwargs)`` hands every keyword it does not use itself to the env. MyoSuite's
envs take ``**kwargs`` and read only a few names out of them (``render_mode``, ``model_recipe``,
...), so a misspelt keyword (``frame_skp=3``) used to be dropped without a word, and a
Gymnasium ``MujocoEnv`` answered with a bare ``TypeError``. Every JoSE raw env class derives from
:class:`StrictKeywordsMixin`, which refuses a keyword the class cannot use before anything is
built; the latent ids (:func:`jose_gym.envs.latent.make_latent_env`) check the wrapper's and the
raw env's keywords together. The error names the nearest valid keyword.

What a class accepts (:func:`env_keywords`) is read from the class itself, so it follows
MyoSuite's and Gymnasium's releases: the named parameters of ``__init__`` (and of MyoSuite's
older ``_setup``) of every class of its MRO, and the names those methods read out of their
``**kwargs`` (``kwargs.get("render_mode")``, ``kwargs.pop("model_recipe", None)``, ``"x" in
kwargs``), found in their source. A name a subclass passes itself (``frame_skip`` to Gymnasium's
``MujocoEnv``) stays in the set: passing it again gives Python's own "multiple values" error.

Example:
    >>> import gymnasium as gym
    >>> import jose_gym  # registers the ids
    >>> try:
    ...     gym.make("JoSE-Baoding-Muscles-v0", frame_skp=3)
    ... except TypeError as error:
    ...     print(str(error).split(";")[0])
    unknown keyword argument 'frame_skp' for JoSEBaodingEnv (did you mean 'frame_skip'?)
    >>> from jose_gym.envs.muscle_finger import MuscleFingerReachEnv
    >>> sorted(env_keywords(MuscleFingerReachEnv))[:4]
    ['camera_id', 'camera_name', 'ctrl_cost_weight', 'default_camera_config']
"""

from __future__ import annotations

import ast
import difflib
import functools
import inspect
import textwrap
from collections.abc import Callable, Iterable, Mapping
from typing import Any

__all__ = [
    "GYMNASIUM_MAKE_KEYWORDS",
    "StrictKeywordsMixin",
    "check_keywords",
    "env_keywords",
    "unknown_keyword_error",
]

GYMNASIUM_MAKE_KEYWORDS = ("max_episode_steps", "disable_env_checker")
"""Keywords ``gymnasium.make`` takes itself: offered as the nearest name of a typo, since a
misspelt one of them reaches the env."""

_METHODS = ("__init__", "_setup")
_NAMED = (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)
_READERS = frozenset({"get", "pop", "setdefault"})
_HINT_CUTOFF = 0.5


def unknown_keyword_error(
    name: str, valid: Iterable[str], target: str, *, takes: str = "it takes"
) -> TypeError:
    """A ``TypeError`` for the unknown keyword ``name`` of ``target``, naming the nearest of
    ``valid`` and listing them all after ``takes``.

    Example:
        >>> print(unknown_keyword_error("pretraind", ["pretrained", "rank"], "JoSE-Baoding-v0"))
        unknown keyword argument 'pretraind' for JoSE-Baoding-v0 (did you mean 'pretrained'?); \
it takes: pretrained, rank
    """
    valid = sorted(set(valid))
    close = difflib.get_close_matches(name, valid, n=1, cutoff=_HINT_CUTOFF)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    return TypeError(
        f"unknown keyword argument {name!r} for {target}{hint}; {takes}: {', '.join(valid)}"
    )


def check_keywords(
    kwargs: Mapping[str, Any],
    valid: Iterable[str],
    target: str,
    *,
    hints: Iterable[str] = GYMNASIUM_MAKE_KEYWORDS,
    takes: str = "it takes",
) -> None:
    """Raise :func:`unknown_keyword_error` for the first keyword of ``kwargs`` not in ``valid``.

    Args:
        kwargs: The keyword arguments given.
        valid: The names ``target`` accepts.
        target: What they are for, in the message (``"JoSE-Baoding-v0"``).
        hints: Further names a typo may be of (default: ``gymnasium.make``'s own).
        takes: What the list of valid names is, in the message.

    Raises:
        TypeError: Naming the unknown keyword and the nearest valid one.
    """
    valid = set(valid)
    for name in kwargs:
        if name not in valid:
            raise unknown_keyword_error(name, valid | set(hints), target, takes=takes)


def _kwargs_reads(function: Callable[..., Any], kwargs_name: str) -> set[str] | None:
    """The string keys ``function`` reads out of its ``**kwargs_name`` (``None``: its source
    cannot be read, so what it reads is unknown)."""
    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(function)))
    except (OSError, TypeError, SyntaxError):
        return None

    def is_kwargs(node: ast.AST) -> bool:
        return isinstance(node, ast.Name) and node.id == kwargs_name

    def text(node: ast.AST) -> str | None:
        return (
            node.value if isinstance(node, ast.Constant) and isinstance(node.value, str) else None
        )

    keys: set[str] = set()
    for node in ast.walk(tree):
        key = None
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute):
            if node.func.attr in _READERS and is_kwargs(node.func.value) and node.args:
                key = text(node.args[0])
        elif isinstance(node, ast.Subscript) and is_kwargs(node.value):
            key = text(node.slice)
        elif isinstance(node, ast.Compare) and len(node.ops) == 1:
            if isinstance(node.ops[0], ast.In | ast.NotIn) and is_kwargs(node.comparators[0]):
                key = text(node.left)
        if key is not None:
            keys.add(key)
    return keys


@functools.cache
def env_keywords(creator: Callable[..., Any]) -> frozenset[str] | None:
    """The keyword arguments an env class (or env-creating function) accepts (module docs).

    Args:
        creator: An env class, or a function that returns an env.

    Returns:
        The names; ``None`` where they cannot be known: a function taking ``**kwargs``, or a
        class method taking ``**kwargs`` whose source is unavailable.

    Example:
        >>> from jose_gym.envs.myohand import JoSEBaodingEnv
        >>> sorted({"frame_skip", "model_recipe", "obs_keys"} & env_keywords(JoSEBaodingEnv))
        ['frame_skip', 'model_recipe', 'obs_keys']
    """
    classes = creator.__mro__ if isinstance(creator, type) else None
    functions: list[Callable[..., Any]] = []
    if classes is None:
        functions.append(creator)
    else:
        for klass in classes:
            if klass is object or klass.__module__ == "gymnasium.utils.ezpickle":
                continue  # object takes nothing; EzPickle records what it is given
            functions += [vars(klass)[m] for m in _METHODS if callable(vars(klass).get(m))]
    names: set[str] = set()
    for function in functions:
        try:
            parameters = list(inspect.signature(function).parameters.values())
        except (TypeError, ValueError):
            return None
        if classes is not None:
            parameters = parameters[1:]  # self
        names |= {p.name for p in parameters if p.kind in _NAMED}
        var_keyword = [p.name for p in parameters if p.kind is inspect.Parameter.VAR_KEYWORD]
        if var_keyword:
            if classes is None:
                return None  # a function that takes anything
            reads = _kwargs_reads(function, var_keyword[0])
            if reads is None:
                return None
            names |= reads
    return frozenset(names)


class StrictKeywordsMixin:
    """Refuse, at construction, a keyword argument the env class cannot use (module docs).

    Put it first among the bases of an env class. It checks the keywords in ``__new__``, so
    nothing of the env is built before the error, and the message names the class and the
    nearest valid keyword. A class whose keywords cannot be read (:func:`env_keywords` gives
    ``None``) is not checked.

    Raises:
        TypeError: For a keyword argument the class does not accept.
    """

    def __new__(cls, *args: Any, **kwargs: Any) -> Any:
        valid = env_keywords(cls)
        if valid is not None:
            check_keywords(kwargs, valid, cls.__name__)
        following = super().__new__
        if following is object.__new__:  # object.__new__ takes no arguments here
            return following(cls)
        return following(cls, *args, **kwargs)

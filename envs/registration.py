"""Gymnasium registration of the JoSE tasks: raw actuator action and latent manifold action.

:data:`MYOHAND_TASKS` lists the paper's MyoHand tasks, :data:`CUSTOM_TASKS` jose_gym's own
muscle-driven envs, :data:`SMALL_BUDGET_TASKS` a MyoSuite task that shows learning on a small
CPU budget, :data:`FIXED_MANIPULATION_TASKS` MyoSuite's fixed-start manipulation tasks,
:data:`CONDITION_TASKS` one of them on a changed body (a tendon transfer) and
:data:`ADROIT_TASKS` Gymnasium-Robotics' Adroit hand tasks (name, entry point, episode length,
kwargs). :func:`register_jose_envs` registers each task twice:
``JoSE-<name>-Muscles-v0`` on the raw action of the body's actuators, and ``JoSE-<name>-v0``
on the k-dimensional latent action of :class:`jose_gym.JoSEActionWrapper` around it, whose
keyword arguments pass through ``gymnasium.make`` (see
:func:`jose_gym.envs.latent.make_latent_env`). A latent id acts on its body's shipped manifold,
frozen and deterministic, where one ships (every task but the Adroit ones), and otherwise learns
one online from scratch. Entry points are strings, so registering imports
neither MyoSuite, Gymnasium-Robotics, MuJoCo nor torch; ``gymnasium.make`` does. Like
MyoSuite's own ids, each MyoHand id ends in MyoSuite's ``MjInstabilityTerminationWrapper``
(MuJoCo divergence terminates the episode).

| tasks | body and raw action | latent id's wrapper | episode |
|---|---|---|---|
| :data:`MYOHAND_TASKS`, HandReach(Fixed) | MyoHand, 39 muscles | rank 15 (the paper's) | 50-200 |
| :data:`FIXED_MANIPULATION_TASKS` | MyoHand, 39 muscles | rank 15 | 50-200 |
| :data:`CONDITION_TASKS` | MyoHand after a tendon transfer, 39 muscles | rank 15 | 200 |
| ``MuscleFinger`` | 3-joint finger, 7 muscles | rank 3 | 100 |
| ``AdroitPen`` | Adroit hand, 24 position servos | ``actuators="all"``, rank 23 | 200 |
| ``AdroitDoor`` | Adroit arm and hand, 28 servos | ``actuators="all"``, rank 25 | 200 |
| ``AdroitHammer`` | Adroit arm and hand, 26 servos | ``actuators="all"``, rank 25 | 200 |
| ``AdroitRelocate`` | Adroit arm and hand, 30 servos | ``actuators="all"``, rank 26 | 200 |

The Adroit ids exist only where gymnasium-robotics is installed (the ``robotics`` extra; it is
looked up, not imported, so registering stays cheap) and are built on its ``AdroitHand<Task>-v1``
ids with their episode length (:mod:`jose_gym.envs.adroit`). Their raw ids keep the
``-Muscles-v0`` suffix of the id scheme, so every ``jose`` verb, :func:`resolve_task` and
:func:`same_body_ids` treat them like the MyoHand ids; the suffix names the raw actuator
commands, here position targets, not muscles. Their ranks are the smallest whose top-k row
space keeps 99.8 % of the unit-free input matrix (each DoF's row of the finite-difference
``d qvel' / d a`` scaled to unit norm), median over 40 states of random play: the criterion
that gives the paper's 15 on the MyoHand (PenTwirl and Baoding, 20 states each). The Adroit
hand has one servo per joint, so its input matrix is square and well conditioned and the
manifold drops only the 1 to 4 least controllable directions.

Example:
    >>> import gymnasium as gym
    >>> from jose_gym.envs.registration import latent_env_id, raw_env_id, register_jose_envs
    >>> ids = register_jose_envs()
    >>> raw_env_id("Baoding"), latent_env_id("Baoding")
    ('JoSE-Baoding-Muscles-v0', 'JoSE-Baoding-v0')
    >>> gym.spec("JoSE-PenTwirl-v0").max_episode_steps
    50
"""

from __future__ import annotations

import contextlib
import difflib
import importlib
import importlib.util
from collections.abc import Mapping
from types import MappingProxyType
from typing import Any, Literal, NamedTuple

import gymnasium as gym
from gymnasium.envs.registration import EnvSpec, WrapperSpec

__all__ = [
    "ADROIT_TASKS",
    "CONDITION_TASKS",
    "CUSTOM_TASKS",
    "FIXED_MANIPULATION_TASKS",
    "INSTABILITY_WRAPPER",
    "MYOHAND_TASKS",
    "REAFFERENTATION_WRAPPER",
    "SMALL_BUDGET_TASKS",
    "MyoHandTask",
    "UnknownTaskError",
    "default_rank",
    "is_latent_id",
    "latent_env_id",
    "pretrained_name",
    "raw_env_id",
    "register_jose_envs",
    "resolve_task",
    "same_body_ids",
    "split_latent_id",
    "task_actuators",
    "task_names",
]

_MODULE = "jose_gym.envs.myohand"
_PAPER_RANK = 15  # Table II (jose_gym.dynamics.TABLE_II; not imported: it brings torch)

INSTABILITY_WRAPPER = WrapperSpec(
    name="MjInstabilityTerminationWrapper",
    entry_point="myosuite.envs.wrappers:MjInstabilityTerminationWrapper",
    kwargs={},
)
"""The outermost wrapper MyoSuite 3.0 gives each of its ids; the raw JoSE ids keep it."""


class MyoHandTask(NamedTuple):
    """One paper task: what ``gymnasium.register`` needs besides the id.

    Attributes:
        name: Task name in the id, ``JoSE-<name>-Muscles-v0`` (the latent id the JoSE wrapper
            registers is meant to be ``JoSE-<name>-v0``).
        entry_point: ``"module:Class"`` of the env.
        max_episode_steps: Episode length (paper appendix F-A).
        kwargs: Constructor kwargs of the id (the class defaults are the paper's settings).
        base_id: The MyoSuite 3.0.0 or Gymnasium-Robotics id the task is built on (``None``
            for jose_gym's own).
        latent_kwargs: Default :class:`jose_gym.JoSEActionWrapper` kwargs of the latent id.
        wrappers: Extra wrappers of the raw id.
        pretrained: Name of the shipped manifold for the task's body
            (:func:`jose_gym.pretrained.pretrained_path`), which
            ``gymnasium.make("JoSE-<name>-v0")`` acts on by default, frozen
            (``pretrained=False``: a new model learned online); ``None`` if none ships, and
            the latent id learns one online.
    """

    name: str
    entry_point: str
    max_episode_steps: int
    kwargs: Mapping[str, Any]
    base_id: str | None
    latent_kwargs: Mapping[str, Any] = MappingProxyType({})
    wrappers: tuple[WrapperSpec, ...] = ()
    pretrained: str | None = None


def _task(
    name: str,
    cls: str,
    steps: int,
    base_id: str,
    pretrained: str,
    module: str = _MODULE,
    **kwargs: Any,
) -> MyoHandTask:
    return MyoHandTask(
        name,
        f"{module}:{cls}",
        steps,
        MappingProxyType(kwargs),
        base_id,
        wrappers=(INSTABILITY_WRAPPER,),
        pretrained=pretrained,
    )


_REORIENT = "reorient_rank15"  # one body and state layout for the whole family

MYOHAND_TASKS: tuple[MyoHandTask, ...] = (
    _task("Baoding", "JoSEBaodingEnv", 200, "myoChallengeBaodingP1-v1", "baoding_rank15"),
    _task(
        "DieReorient",
        "JoSEDieReorientEnv",
        150,
        "myoChallengeDieReorientP2-v0",
        "diereorient_rank15",
    ),
    _task("PenTwirl", "JoSEPenTwirlEnv", 50, "myoHandPenTwirlRandom-v0", "pentwirl_rank15"),
    _task("KeyTurn", "JoSEKeyTurnEnv", 200, "myoHandKeyTurnRandom-v0", "keyturn_rank15"),
    _task("Reorient8", "JoSEReorient8Env", 50, "myoHandReorient8-v0", _REORIENT),
    _task(
        "Reorient8Sparse",
        "JoSEReorient8Env",
        50,
        "myoHandReorient8-v0",
        _REORIENT,
        reward_type="sparse",
    ),
    _task("Reorient100", "JoSEReorient100Env", 50, "myoHandReorient100-v0", _REORIENT),
    _task("ReorientID", "JoSEReorientIDEnv", 50, "myoHandReorientID-v0", _REORIENT),
    _task("ReorientOOD", "JoSEReorientOODEnv", 50, "myoHandReorientOOD-v0", _REORIENT),
)
"""The paper's MyoHand tasks, in the paper's order."""

CUSTOM_TASKS: tuple[MyoHandTask, ...] = (
    MyoHandTask(
        "MuscleFinger",
        "jose_gym.envs.muscle_finger:MuscleFingerReachEnv",
        100,
        MappingProxyType({}),
        None,
        latent_kwargs=MappingProxyType({"rank": 3}),
        pretrained="musclefinger_rank3",
    ),
)
"""jose_gym's own muscle-driven envs (a 3-joint, 7-muscle finger: manifold rank at most 3)."""

SMALL_BUDGET_TASKS: tuple[MyoHandTask, ...] = (
    MyoHandTask(
        "HandReach",
        "jose_gym.envs.myohand_basic:JoSEHandReachEnv",
        100,
        MappingProxyType({}),
        "myoHandReachRandom-v0",
        wrappers=(INSTABILITY_WRAPPER,),
        pretrained="handreach_rank15",
    ),
    MyoHandTask(
        "HandReachFixed",
        "jose_gym.envs.myohand_basic:JoSEHandReachFixedEnv",
        100,
        MappingProxyType({}),
        "myoHandReachFixed-v0",
        wrappers=(INSTABILITY_WRAPPER,),
        pretrained="handreach_rank15",  # HandReach's body and state layout
    ),
)
"""MyoSuite tasks outside the paper where learning shows within a 2-core CPU budget."""

_FIXED = "jose_gym.envs.myohand_fixed"

FIXED_MANIPULATION_TASKS: tuple[MyoHandTask, ...] = (
    # each on its body's shipped manifold: the Random variant's body and state layout
    _task(
        "KeyTurnFixed",
        "JoSEKeyTurnFixedEnv",
        200,
        "myoHandKeyTurnFixed-v0",
        "keyturn_rank15",
        _FIXED,
    ),
    _task(
        "PenTwirlFixed",
        "JoSEPenTwirlFixedEnv",
        50,
        "myoHandPenTwirlFixed-v0",
        "pentwirl_rank15",
        _FIXED,
    ),
    # a body of its own (hand + free object: state size 98), played on this task itself
    _task(
        "ObjHoldFixed",
        "JoSEObjHoldFixedEnv",
        75,
        "myoHandObjHoldFixed-v0",
        "objhold_rank15",
        _FIXED,
    ),
)
"""MyoSuite's fixed-start manipulation tasks on their bodies' shipped manifolds
(:mod:`jose_gym.envs.myohand_fixed`): the learning comparison's tasks. KeyTurnFixed and
PenTwirlFixed share the manifold of their Random variant (a paper task); ObjHoldFixed's
(``objhold_rank15``) was played on it, and MyoSuite's ``myoHandObjHoldRandom-v0`` is not
registered (it redraws the object's size each episode, which a restored physics state does
not carry)."""


REAFFERENTATION_WRAPPER = WrapperSpec(
    name="ReafferentationWrapper",
    entry_point="myosuite.envs.wrappers:ReafferentationWrapper",
    kwargs={},
)
"""MyoSuite 3.0's tendon transfer of its ``myoReaf*`` ids: EIP's command drives EPL, EIP is
silenced (a stage in the env's own action map)."""

CONDITION_TASKS: tuple[MyoHandTask, ...] = (
    MyoHandTask(
        "ReafKeyTurnFixed",
        f"{_FIXED}:JoSEKeyTurnFixedEnv",
        200,
        MappingProxyType({}),
        "myoReafHandKeyTurnFixed-v0",
        wrappers=(REAFFERENTATION_WRAPPER, INSTABILITY_WRAPPER),  # MyoSuite's order
        pretrained="keyturn_rank15",  # the healthy body's: what online learning adapts
    ),
)
"""A fixed task on a body unlike the one its manifold was fitted on: KeyTurnFixed after
MyoSuite's tendon transfer (``myoReafHandKeyTurnFixed-v0``). Its latent id acts on the healthy
KeyTurn manifold (same MuJoCo model and state layout), frozen by default; ``learn=True``
fine-tunes it to the new body. On the simulator the healthy manifold reaches 0.78 of a
per-state oracle's gain over a random subspace here (0.96 on its own body), and 0.93 after 100k
steps of online fine-tuning (``benchmarks/online_manifold_physics.py --task
JoSE-ReafKeyTurnFixed-v0``)."""


def _adroit(name: str, base_id: str, rank: int) -> MyoHandTask:
    return MyoHandTask(
        name,
        f"jose_gym.envs.adroit:JoSE{name}Env",
        200,  # Gymnasium-Robotics 1.4.2's max_episode_steps of every AdroitHand*-v1 id
        MappingProxyType({}),
        base_id,
        latent_kwargs=MappingProxyType({"actuators": "all", "rank": rank}),
    )


ADROIT_TASKS: tuple[MyoHandTask, ...] = (
    _adroit("AdroitPen", "AdroitHandPen-v1", 23),
    _adroit("AdroitDoor", "AdroitHandDoor-v1", 25),
    _adroit("AdroitHammer", "AdroitHandHammer-v1", 25),
    _adroit("AdroitRelocate", "AdroitHandRelocate-v1", 26),
)
"""Gymnasium-Robotics' Adroit hand tasks on all its position actuators (module docstring);
registered only where gymnasium-robotics is installed."""

_ROBOTICS_INSTALL = "pip install 'jose_gym[robotics]' (gymnasium-robotics)"


def _robotics_available() -> bool:
    """Whether gymnasium-robotics is installed: found on the path, not imported (importing it
    takes a quarter of a second and prints a notice)."""
    try:
        return importlib.util.find_spec("gymnasium_robotics") is not None
    except (ImportError, ValueError):
        return False


def _tasks() -> tuple[MyoHandTask, ...]:
    """Every task to register here: the Adroit ones only with gymnasium-robotics."""
    adroit = ADROIT_TASKS if _robotics_available() else ()
    return (
        MYOHAND_TASKS
        + CUSTOM_TASKS
        + SMALL_BUDGET_TASKS
        + FIXED_MANIPULATION_TASKS
        + CONDITION_TASKS
        + adroit
    )


_LATENT_ENTRY_POINT = "jose_gym.envs.latent:make_latent_env"


def task_names() -> list[str]:
    """Names of every registered task, in registration order (the Adroit tasks last, where
    gymnasium-robotics is installed).

    Example:
        >>> task_names()[:3]
        ['Baoding', 'DieReorient', 'PenTwirl']
    """
    return [task.name for task in _tasks()]


def raw_env_id(name: str) -> str:
    """Gymnasium id of a task on the raw muscle action.

    Args:
        name: A task name of :func:`task_names`, e.g. ``"Baoding"``.

    Returns:
        ``"JoSE-<name>-Muscles-v0"`` (for every body: the suffix names its raw actuator
        commands, which are position targets on the Adroit hand).

    Raises:
        ValueError: If ``name`` is not a task name (for an Adroit task without
            gymnasium-robotics: saying how to install it).

    Example:
        >>> raw_env_id("Reorient8Sparse")
        'JoSE-Reorient8Sparse-Muscles-v0'
    """
    names = task_names()
    if name not in names:
        if name in {task.name for task in ADROIT_TASKS}:
            raise ValueError(f"task {name!r} needs {_ROBOTICS_INSTALL}")
        raise ValueError(f"unknown task {name!r}; use one of {names}")
    return f"JoSE-{name}-Muscles-v0"


def latent_env_id(name: str) -> str:
    """Gymnasium id of a task on the latent JoSE action: ``"JoSE-<name>-v0"``.

    Example:
        >>> latent_env_id("PenTwirl")
        'JoSE-PenTwirl-v0'
    """
    raw_env_id(name)  # validates the name
    return f"JoSE-{name}-v0"


def split_latent_id(env_id: str) -> tuple[str, dict[str, Any]]:
    """The raw id behind a JoSE id, and the latent id's wrapper settings.

    A latent id ``JoSE-<name>-v0`` gives its raw id and its own settings (such as
    ``JoSE-MuscleFinger-v0``'s ``rank=3``); a raw id gives itself and the settings of its
    latent twin; any other id gives itself and no settings.

    Example:
        >>> _ = register_jose_envs()
        >>> split_latent_id("JoSE-MuscleFinger-v0")
        ('JoSE-MuscleFinger-Muscles-v0', {'rank': 3})
        >>> split_latent_id("JoSE-MuscleFinger-Muscles-v0")
        ('JoSE-MuscleFinger-Muscles-v0', {'rank': 3})
    """
    spec = _latent_spec(env_id)
    if spec is None:
        return env_id, {}
    internal = ("raw_id", "pretrained_name")
    return spec.kwargs["raw_id"], {k: v for k, v in spec.kwargs.items() if k not in internal}


def is_latent_id(env_id: str) -> bool:
    """Whether ``env_id`` is a registered latent JoSE id (not its raw twin, nor another id).

    Example:
        >>> _ = register_jose_envs()
        >>> is_latent_id("JoSE-MuscleFinger-v0"), is_latent_id("JoSE-MuscleFinger-Muscles-v0")
        (True, False)
    """
    return split_latent_id(env_id)[0] != env_id


def _latent_spec(env_id: str) -> EnvSpec | None:
    """The registered latent id's spec of ``env_id`` (the id itself or its raw id), else None."""
    for spec in gym.registry.values():
        if spec.entry_point == _LATENT_ENTRY_POINT and env_id in (spec.id, spec.kwargs["raw_id"]):
            return spec
    return None


def pretrained_name(env_id: str) -> str | None:
    """The shipped manifold of a JoSE id's task (latent or raw id), ``None`` if none ships.

    Example:
        >>> _ = register_jose_envs()
        >>> pretrained_name("JoSE-PenTwirl-Muscles-v0"), pretrained_name("JoSE-MuscleFinger-v0")
        ('pentwirl_rank15', 'musclefinger_rank3')
    """
    spec = _latent_spec(env_id)
    return None if spec is None else spec.kwargs["pretrained_name"]


def default_rank(task: str) -> int:
    """A task's manifold dimension: its latent id's rank, else the paper's 15 (Table II).

    Example:
        >>> _ = register_jose_envs()
        >>> default_rank("PenTwirl"), default_rank("MuscleFinger")
        (15, 3)
    """
    return int(split_latent_id(resolve_task(task))[1].get("rank", _PAPER_RANK))


def task_actuators(task: str) -> Literal["muscles", "all"]:
    """The actuators a task's manifold drives: its latent id's, else the muscles.

    Example:
        >>> _ = register_jose_envs()
        >>> task_actuators("PenTwirl")
        'muscles'
    """
    return split_latent_id(resolve_task(task))[1].get("actuators", "muscles")


def same_body_ids(env_id: str) -> tuple[str, ...]:
    """The ids a dynamics checkpoint for ``env_id``'s body may have been made on.

    A checkpoint's metadata records the ``task`` it was trained on (``jose pretrain`` writes
    the id it was given, resolved to a raw id when it was a JoSE name or latent id); it fits
    ``env_id`` when that task is ``env_id``'s own (its raw id, latent id or the MyoSuite id it
    is built on) or one of the tasks that share its shipped checkpoint, one body and state
    layout (the Reorient family). For :func:`jose_gym.dynamics.load_dynamics`'s ``task``.

    Args:
        env_id: A JoSE task's raw or latent id, or the MyoSuite id a JoSE task is built on;
            any other id gives just itself.

    Returns:
        The ids, ``env_id``'s raw id first.

    Example:
        >>> same_body_ids("JoSE-PenTwirl-v0")  # doctest: +NORMALIZE_WHITESPACE
        ('JoSE-PenTwirl-Muscles-v0', 'JoSE-PenTwirl-v0', 'myoHandPenTwirlRandom-v0',
         'JoSE-PenTwirlFixed-Muscles-v0', 'JoSE-PenTwirlFixed-v0', 'myoHandPenTwirlFixed-v0')
        >>> "JoSE-Reorient100-Muscles-v0" in same_body_ids("JoSE-ReorientID-Muscles-v0")
        True
    """
    raw, _ = split_latent_id(env_id)
    tasks = _tasks()
    own = next(
        (task for task in tasks if raw in (f"JoSE-{task.name}-Muscles-v0", task.base_id)),
        None,
    )
    if own is None:
        return tuple(dict.fromkeys((raw, env_id)))
    family = [own] + [
        task
        for task in tasks
        if task is not own and own.pretrained is not None and task.pretrained == own.pretrained
    ]
    ids = [raw]
    for task in family:
        ids += [raw_env_id(task.name), latent_env_id(task.name)]
        ids += [task.base_id] if task.base_id else []
    return tuple(dict.fromkeys(ids))


def _register_once(env_id: str, entry_point: str, steps: int, kwargs: dict, wrappers) -> None:
    existing = gym.registry.get(env_id)
    if (
        existing is not None
        and existing.entry_point == entry_point
        and existing.max_episode_steps == steps
        and existing.kwargs == kwargs
    ):
        return
    gym.register(
        id=env_id,
        entry_point=entry_point,
        max_episode_steps=steps,
        kwargs=kwargs,
        additional_wrappers=wrappers,
    )


def register_jose_envs() -> tuple[str, ...]:
    """Register every task, raw and latent, with Gymnasium, once.

    Idempotent: an id already registered with the same entry point, episode length and
    kwargs is left alone, so repeated calls (and repeated imports) warn about nothing. The
    Adroit ids (:data:`ADROIT_TASKS`) are registered only where gymnasium-robotics is installed.

    Returns:
        The raw ids, then the latent ids, in task order.

    Example:
        >>> register_jose_envs() == register_jose_envs()
        True
    """
    raw, latent = [], []
    for task in _tasks():
        raw_id = raw_env_id(task.name)
        _register_once(
            raw_id, task.entry_point, task.max_episode_steps, dict(task.kwargs), task.wrappers
        )
        latent_id = latent_env_id(task.name)
        _register_once(
            latent_id,
            _LATENT_ENTRY_POINT,
            task.max_episode_steps,
            {"raw_id": raw_id, "pretrained_name": task.pretrained, **task.latent_kwargs},
            (),
        )
        raw.append(raw_id)
        latent.append(latent_id)
    return (*raw, *latent)


class UnknownTaskError(ValueError):
    """A task name that is not registered; the message lists what exists."""


def _register_all(task: str | None = None) -> None:
    """Register the JoSE ids and MyoSuite's, then Gymnasium-Robotics' where it is installed
    and ``task`` is still unknown (``None``: always).

    Why only then: importing gymnasium_robotics prints its Adroit reward notice
    (farama_notifications) on stderr, which headed the output of every ``jose`` command,
    MyoHand runs included; the JoSE Adroit ids need no import to be registered.
    """
    register_jose_envs()
    with contextlib.suppress(ImportError):
        importlib.import_module("myosuite")
    if task is not None and (task in task_names() or task in gym.registry):
        return
    try:
        package = importlib.import_module("gymnasium_robotics")
    except ImportError:
        return
    gym.register_envs(package)


def resolve_task(task: str) -> str:
    """The raw muscle env id of a task: a name, a latent id, a raw id or any registered id.

    The one task resolver of every ``jose`` verb. ``"PenTwirl"``, ``"JoSE-PenTwirl-v0"``
    and ``"JoSE-PenTwirl-Muscles-v0"`` all give ``"JoSE-PenTwirl-Muscles-v0"``; another
    registered Gymnasium id (MyoSuite's, Gymnasium-Robotics') and a ``"module:Id"`` that
    Gymnasium imports itself are returned unchanged.

    Raises:
        UnknownTaskError: If nothing of that name is registered; lists the JoSE tasks and
            close matches (for an Adroit name or id without gymnasium-robotics: says how to
            install it).

    Example:
        >>> resolve_task("JoSE-PenTwirl-v0"), resolve_task("KeyTurn")
        ('JoSE-PenTwirl-Muscles-v0', 'JoSE-KeyTurn-Muscles-v0')
    """
    _register_all(task)
    names = task_names()
    if task in names:
        return raw_env_id(task)
    adroit = {task.name for task in ADROIT_TASKS}
    adroit |= {f"JoSE-{name}{suffix}" for name in adroit for suffix in ("-v0", "-Muscles-v0")}
    if task in adroit and task not in gym.registry:
        raise UnknownTaskError(f"task {task!r} needs {_ROBOTICS_INSTALL}")
    if ":" in task or task in gym.registry:
        return split_latent_id(task)[0]
    by_lower = {name.lower(): name for name in [*names, *gym.registry]}
    close = difflib.get_close_matches(task.lower(), list(by_lower), n=5, cutoff=0.6)
    hint = (
        "did you mean: " + ", ".join(by_lower[c] for c in close)
        if close
        else f"none of the {len(gym.registry)} registered ids is close (list them with "
        "python -c 'import gymnasium, myosuite; print(*gymnasium.registry, sep=chr(10))')"
    )
    raise UnknownTaskError(
        f"unknown task {task!r}; {hint}; JoSE tasks: {', '.join(names)}, or any registered "
        "Gymnasium id of a muscle-driven MuJoCo env"
    )

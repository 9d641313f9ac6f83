"""COMET's benchmark tasks, registered with gymnasium on import.

>>> import gymnasium as gym, comet.envs
>>> env = gym.make("comet/ObjectGoal-v0")

``resolve_task`` turns a short name ("ObjectGoal") or any registered gymnasium id into
an id; ``make_env`` and ``make_vector_env`` build environments from either.
"""

from __future__ import annotations

import importlib

import gymnasium as gym

from comet.errors import CometError

TASKS = {
    "ObjectGoal": "comet.envs.object_goal:ObjectGoalEnv",
    "ObjectInteraction": "comet.envs.object_interaction:ObjectInteractionEnv",
    "ObjectComparison": "comet.envs.odd_one_out:ObjectComparisonEnv",
    "PropertyComparison": "comet.envs.odd_one_out:PropertyComparisonEnv",
    "RandomObjs": "comet.envs.random_objs:RandomObjsEnv",
    "DefendTheLine": "comet.envs.defend_the_line:DefendTheLineEnv",  # comet-rl[vizdoom]
    "ObjectReaching": "comet.envs.object_reaching:ObjectReachingEnv",  # comet-rl[causalworld]
    "BlockLifting": "comet.envs.block_lifting:BlockLiftingEnv",  # comet-rl[robosuite]
    "CubePushing": "comet.envs.cube_pushing:CubePushingEnv",  # comet-rl[maniskill]
}
# the tasks drawn with our shape sprites (the others run in simulators)
SHAPE_TASKS = ("ObjectGoal", "ObjectInteraction", "ObjectComparison", "PropertyComparison",
               "RandomObjs")

for _name, _entry_point in TASKS.items():
    if f"comet/{_name}-v0" not in gym.registry:
        gym.register(id=f"comet/{_name}-v0", entry_point=_entry_point)


def resolve_task(name: str) -> str:
    """Map a task name to a registered gymnasium id, or raise a CometError that lists them.
    ``module:EnvId`` (gymnasium's own form) imports the module that registers the id
    first, so a run that records it finds a custom env again when it is evaluated."""
    if name in TASKS:
        return f"comet/{name}-v0"
    if ":" in name:
        module, env_id = name.split(":", 1)
        try:
            importlib.import_module(module)
        except ImportError as e:
            raise CometError(f"task {name!r}: cannot import {module!r} ({e})") from e
        if env_id not in gym.registry:
            raise CometError(f"task {name!r}: importing {module!r} did not register {env_id!r}")
        return env_id
    if name in gym.registry:
        return name
    known = ", ".join(TASKS)
    raise CometError(
        f"unknown task {name!r}: use one of {known} or any registered gymnasium id "
        f"(e.g. comet/ObjectGoal-v0), or module:EnvId for one a module registers")


def pixels_optional(task: str) -> bool:
    """Whether the task's env takes ``pixels=False`` (step without its camera, observe
    its object table; its class's ``metadata["pixels_optional"]``), read from the
    registry without building one."""
    entry = gym.spec(resolve_task(task)).entry_point  # "module:Class" or the class itself
    creator = (gym.envs.registration.load_env_creator(entry) if isinstance(entry, str)
               else entry)
    return bool(getattr(creator, "metadata", {}).get("pixels_optional", False))


def make_env(task: str, **kwargs) -> gym.Env:
    return gym.make(resolve_task(task), **kwargs)


class NamedErrors(gym.Wrapper):
    """Copy ``index`` of a vector env: an exception from the env comes out as a message
    naming the copy and the step of its episode (a vector env's own traceback says
    neither)."""

    def __init__(self, env: gym.Env, index: int):
        super().__init__(env)
        self.index, self.t = index, 0

    def _raise(self, e: Exception, where: str):
        if isinstance(e, CometError):
            raise e
        raise CometError(f"env copy {self.index} ({self.env.spec.id if self.env.spec else '?'})"
                         f" raised {where}: {type(e).__name__}: {e}") from e

    def reset(self, **kwargs):
        self.t = 0
        try:
            return self.env.reset(**kwargs)
        except Exception as e:
            self._raise(e, "in reset")

    def step(self, action):
        self.t += 1
        try:
            return self.env.step(action)
        except Exception as e:
            self._raise(e, f"at step {self.t} of its episode")


def make_vector_env(task: str, num_envs: int, asynchronous: bool = False,
                    autoreset_mode: gym.vector.AutoresetMode = gym.vector.AutoresetMode.SAME_STEP,
                    reward_scale: float = 1.0, **kwargs) -> gym.vector.VectorEnv:
    """``num_envs`` copies of a task in one vector env. With the default SAME_STEP
    autoreset a finished environment is reset inside the step that ended it (the
    observation returned is the new episode's first; ``info["final_obs"]`` holds the
    last). ``reset(seed=s)`` seeds environment i with s + i. ``reward_scale``: each
    reward times it (``info["is_success"]`` is the task's own)."""
    if num_envs < 1:
        raise CometError(f"num_envs must be >= 1, got {num_envs}")
    env_id = resolve_task(task)

    def make(i: int) -> gym.Env:
        env = gym.make(env_id, **kwargs)
        if reward_scale != 1.0:
            env = gym.wrappers.TransformReward(env, lambda r: reward_scale * r)
        return NamedErrors(env, i)

    fns = [lambda i=i: make(i) for i in range(num_envs)]
    if asynchronous:
        return gym.vector.AsyncVectorEnv(fns, autoreset_mode=autoreset_mode)
    return gym.vector.SyncVectorEnv(fns, autoreset_mode=autoreset_mode)

"""Object Reaching (SPEC §2.2): OCRL's ``cw-target-N4C4S1S1`` on CausalWorld's TriFinger.
Four 0.055 m cubes stand in the arena (visual only: they do not collide), one of them
blue, the target; the others green, yellow or red at random. Only the middle finger
(index 1, "120") moves: an action is its three CausalWorld-normalised joint positions in
[-1, 1]; the other two fingers stay raised. Control at 25 Hz (10 simulation steps of
250 Hz a step), 125 steps an episode.

Rules (OCRL's): the fingertip reaches a cube when the mean over x, y, z of |tip - cube
centre| is below 0.021 m; reaching the target pays 1 x dt = 0.04 and ends the episode,
reaching a distractor ends it with 0. ``info["is_success"]``: the reward was paid.
``hard=True`` (the default, the paper's): cube positions uniform on the disc of radius
0.15 over angles (-3.14, 0.785), no two within 0.065 on both x and y; ``hard=False``:
four fixed positions (ours; OCRL's are not published).

Observations: the arena from OCRL's camera (target (0, 0, 0), distance 0.6, yaw 0, pitch
-60, field of view 60, aspect 4:3, near 0.1), rendered straight at ``render_size``
square (the paper renders 320x240 and resizes to 64x64: the same projection;
``render_from=(320, 240)`` does exactly that, 5x slower).

``info["objects"]``: the oracle table, rows [colour, shape, size, x, y, z] (the 2D tasks'
columns with z added): the four cubes (colour 0 blue, 1 green, 2 yellow, 3 red; size
0.055; their centre) and last the fingertip (colour 4, size 0, its position), all in
metres. ``masks=True`` adds ``info["masks"]`` (6, H, W) from pybullet's segmentation:
background, the cubes in table order, then the moving finger.

``pixels=False`` (comet.envs.simulator) steps without the camera, about 80% of a step.

Needs ``pip install 'comet-rl[causalworld]'`` and then, as CausalWorld 1.2's metadata
leaves scipy out and pins an old numpy, ``pip install --no-deps causal_world==1.2``
(the Makefile's set-up does both).
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import torch
import torch.nn.functional as F

from comet.envs.simulator import SimulatorEnv
from comet.errors import CometError

CUBE_SIZE = 0.055
CUBE_HEIGHT = 0.0325  # the centre's z: the cube on the floor
REACH_DISTANCE = 0.021
MAX_STEPS = 125
SKIP_FRAME = 10
DT = SKIP_FRAME / 250.0  # 0.04 s a step
COLOURS = {"blue": (0, 0, 1), "green": (0, 1, 0), "yellow": (1, 1, 0), "red": (1, 0, 0)}
DISTRACTORS = ("green", "yellow", "red")
FINGERTIP = len(COLOURS)  # the fingertip's colour id in the table
RAISED = np.array([-1.56, -0.08, -2.7])  # joint angles of a raised finger
DISC = {"radius": 0.15, "angles": (-3.14, 0.785), "gap": 0.065}
EASY_POSITIONS = ((0.1, 0.0), (-0.05, 0.09), (-0.07, -0.07), (0.04, -0.11))  # ours
CAMERA = {"distance": 0.6, "yaw": 0, "pitch": -60, "fov": 60, "aspect": 4 / 3, "near": 0.1}
MOVING_FINGER_LINKS = range(6, 11)  # finger_base_link_120 ... finger_tip_link_120


def _causal_world():
    try:
        import pybullet
        from causal_world.envs import CausalWorld
        from causal_world.task_generators.base_task import BaseTask
    except ImportError as e:
        raise CometError("Object Reaching needs CausalWorld: pip install "
                         "'comet-rl[causalworld]' && pip install --no-deps causal_world==1.2"
                         ) from e
    return pybullet, CausalWorld, BaseTask


def _arena_task(base_task):
    """A CausalWorld task that only builds the stage: four silhouette cubes. Rewards
    and the episode's end are this module's, from the simulator's positions."""

    class Arena(base_task):
        def __init__(self):
            super().__init__(task_name="comet_object_reaching", variables_space="space_a_b",
                             fractional_reward_weight=0, dense_reward_weights=np.array([]),
                             activate_sparse_reward=True)

        def _set_up_stage_arena(self):
            for i, (x, y) in enumerate(EASY_POSITIONS):
                self._stage.add_silhoutte_general_object(
                    name=f"obj_{i}", shape="cube", position=np.array([x, y, CUBE_HEIGHT]),
                    size=np.full(3, CUBE_SIZE), color=np.array(COLOURS["blue"], float))
            self._task_stage_observation_keys = []

        def get_desired_goal(self):
            return np.zeros(3)

        def get_achieved_goal(self):
            return np.zeros(3)

        def _goal_reward(self, achieved_goal, desired_goal):
            return np.array(1.0)

        def _check_preliminary_success(self, goal_reward):
            return False

        def _calculate_dense_rewards(self, desired_goal, achieved_goal):
            return [], None

        def _update_task_state(self, update_task_info):
            pass

        def _set_task_state(self):
            pass

    return Arena()


class _GlobalRngKept:
    """CausalWorld draws from numpy's global RNG inside its calls; the env's episodes come
    from its own seeded RNG, and the caller's global one is left as it was."""

    def __enter__(self):
        self.state = np.random.get_state()  # noqa: NPY002

    def __exit__(self, *exc) -> None:
        np.random.set_state(self.state)  # noqa: NPY002


class ObjectReachingEnv(SimulatorEnv):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 25,
                "object_categories": {"colour": len(COLOURS) + 1, "shape": 1},
                "object_columns": 6, "pixels_optional": True}

    def __init__(self, render_size: int = 64, masks: bool = False, hard: bool = True,
                 max_steps: int = MAX_STEPS, render_from: tuple[int, int] | None = None,
                 render_mode: str | None = "rgb_array", pixels: bool = True):
        super().__init__(render_size, masks, max_steps, render_mode, pixels,
                         table_rows=len(EASY_POSITIONS) + 1)
        self.pybullet, causal_world, base_task = _causal_world()
        self.hard = hard
        self.render_from = None if render_from is None else tuple(int(v) for v in render_from)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
        with _GlobalRngKept():  # CausalWorld's constructor seeds numpy's global RNG
            self.sim_env = causal_world(task=_arena_task(base_task), skip_frame=SKIP_FRAME,
                                      enable_visualization=False,
                                      action_mode="joint_positions", normalize_actions=True,
                                      max_episode_length=10**9)
        self.client = self.sim_env._pybullet_client_full_id  # the one client of this mode
        self.raised = self.robot.normalize_observation_for_key(np.tile(RAISED, 3),
                                                               "joint_positions")
        self.robot_id = 1  # the TriFinger body (0 is the floor)
        self.colour_ids = np.zeros(len(EASY_POSITIONS), np.int64)

    # CausalWorld may rebuild its world on reset: its objects are looked up each time
    @property
    def robot(self):
        return self.sim_env.get_robot()

    @property
    def cubes(self) -> list:
        stage = self.sim_env.get_stage()
        return [stage.get_object(f"obj_{i}") for i in range(len(EASY_POSITIONS))]

    # ----- gymnasium ------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        positions = self._positions()
        names = ["blue"] + [DISTRACTORS[i] for i in self.np_random.integers(3, size=3)]
        self.colour_ids = np.array([list(COLOURS).index(n) for n in names])
        with _GlobalRngKept():
            self.sim_env.reset()
            for cube, (x, y), name in zip(self.cubes, positions, names, strict=True):
                cube.apply_interventions({"cartesian_position": np.array([x, y, CUBE_HEIGHT]),
                                          "color": np.array(COLOURS[name], float)})
            self.robot.reset_state(joint_positions=self.robot.denormalize_observation_for_key(
                self.raised, "joint_positions"))
        self.steps = 0
        self._last = self._observe()
        return self._last

    def step(self, action):
        action = np.asarray(action, np.float64)
        if action.shape != (3,) or not np.isfinite(action).all():
            raise ValueError(f"action must be 3 finite joint positions, got {action!r}")
        full = self.raised.copy()
        full[3:6] = np.clip(action, -1.0, 1.0)
        with _GlobalRngKept():
            self.sim_env.step(full)
        self.steps += 1
        self._last = obs, info = self._observe()
        distances = self.tip_distances()
        reached = distances < REACH_DISTANCE
        success = bool(reached[0])
        terminated = bool(reached.any())
        truncated = not terminated and self.steps >= self.max_steps
        return obs, DT if success else 0.0, terminated, truncated, dict(info, is_success=success)

    # ----- state ------------------------------------------------------------------------
    def _positions(self) -> list[tuple[float, float]]:
        if not self.hard:
            return list(EASY_POSITIONS)
        chosen: list[tuple[float, float]] = []
        while len(chosen) < len(EASY_POSITIONS):
            angle = self.np_random.uniform(*DISC["angles"])
            radius = math.sqrt(self.np_random.uniform(0, DISC["radius"] ** 2))
            x, y = radius * math.cos(angle), radius * math.sin(angle)
            if all(abs(x - a) >= DISC["gap"] or abs(y - b) >= DISC["gap"] for a, b in chosen):
                chosen.append((x, y))
        return chosen

    def tip(self) -> np.ndarray:
        """The moving finger's tip (x, y, z), from the robot's state."""
        return np.asarray(self.robot.get_latest_full_state()["end_effector_positions"][3:6])

    def cube_centres(self) -> np.ndarray:
        stage = self.sim_env.get_stage()
        return np.stack([stage.get_object_state(f"obj_{i}", "cartesian_position")
                         for i in range(len(EASY_POSITIONS))])

    def tip_distances(self) -> np.ndarray:
        """Per cube, the mean over x, y, z of |tip - centre| (the reach test's)."""
        return np.abs(self.cube_centres() - self.tip()).mean(1)

    def object_table(self) -> np.ndarray:
        table = np.zeros((len(EASY_POSITIONS) + 1, 6), np.float32)
        table[:-1, 0] = self.colour_ids
        table[:-1, 2] = CUBE_SIZE
        table[:-1, 3:] = self.cube_centres()
        table[-1, 0] = FINGERTIP
        table[-1, 3:] = self.tip()
        return table

    # ----- camera -----------------------------------------------------------------------
    def _observe(self) -> tuple[np.ndarray, dict]:
        info = {"objects": self.object_table(), "is_success": False}
        if not self.pixels:
            return info["objects"].copy(), info
        rgb, seg = self._camera()
        if self.return_masks:
            info["masks"] = self._masks(seg)
        return rgb, info

    def _frame(self) -> np.ndarray:
        return self._camera()[0]

    def _camera(self) -> tuple[np.ndarray, np.ndarray]:
        pb = self.pybullet
        width, height = self.render_from or (self.render_size, self.render_size)
        view = pb.computeViewMatrixFromYawPitchRoll(
            cameraTargetPosition=[0, 0, 0], distance=CAMERA["distance"], yaw=CAMERA["yaw"],
            pitch=CAMERA["pitch"], roll=0, upAxisIndex=2, physicsClientId=self.client)
        projection = pb.computeProjectionMatrixFOV(
            fov=CAMERA["fov"], aspect=CAMERA["aspect"], nearVal=CAMERA["near"], farVal=100.0,
            physicsClientId=self.client)
        flags = pb.ER_SEGMENTATION_MASK_OBJECT_AND_LINKINDEX if self.return_masks else 0
        _, _, rgba, _, seg = pb.getCameraImage(width, height, view, projection, flags=flags,
                                               renderer=pb.ER_TINY_RENDERER,
                                               physicsClientId=self.client)
        rgb = np.asarray(rgba, np.uint8).reshape(height, width, 4)[..., :3]
        seg = np.asarray(seg, np.int64).reshape(height, width)
        if self.render_from is not None:
            rgb = self._resize(rgb)
            seg = self._resize_nearest(seg)
        return rgb, seg

    def _resize(self, rgb: np.ndarray) -> np.ndarray:
        x = torch.from_numpy(np.ascontiguousarray(rgb)).permute(2, 0, 1)[None].float()
        y = F.interpolate(x, size=(self.render_size,) * 2, mode="bilinear", antialias=True,
                          align_corners=False)[0]
        return y.round().clamp(0, 255).to(torch.uint8).permute(1, 2, 0).numpy()

    def _resize_nearest(self, seg: np.ndarray) -> np.ndarray:
        rows = (np.arange(self.render_size) + 0.5) * seg.shape[0] / self.render_size
        cols = (np.arange(self.render_size) + 0.5) * seg.shape[1] / self.render_size
        return seg[rows.astype(int)[:, None], cols.astype(int)[None, :]]

    def _masks(self, seg: np.ndarray) -> np.ndarray:
        body = np.where(seg >= 0, seg & ((1 << 24) - 1), -1)
        link = np.where(seg >= 0, (seg >> 24) - 1, -2)
        masks = [body == cube.get_block_ids()[0] for cube in self.cubes]
        masks.append((body == self.robot_id) & np.isin(link, list(MOVING_FINGER_LINKS)))
        masks = np.stack(masks)
        return np.concatenate([~masks.any(0, keepdims=True), masks])

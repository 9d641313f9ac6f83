"""Cube Pushing (SPEC §2.2): ManiSkill3's ``PushCube-v1``. A Panda arm pushes a 4 cm cube
(x, y uniform in [-0.1, 0.1]) into a goal disc of radius 0.1 centred 0.2 m ahead of it
along x. An action is Box(-1, 1, (8,)): ManiSkill's ``pd_joint_delta_pos`` (seven joint
deltas and the gripper). 20 Hz control, 50 steps an episode.

Rules and reward are the package's own: success when the cube's x, y are within the
goal's radius of its centre and the cube is on the table (z < half-size + 5 mm), which
ends the episode (ManiSkill's termination); the reward is ManiSkill's
``normalized_dense`` (reaching the pose behind the cube, then placing it, then keeping it
down, 1 on success). The paper's "pose 0.01, place 0.1" are this reward's two
thresholds: the push pose counts as reached within 0.01 m, and the goal's radius is 0.1.

Observations: ManiSkill's ``base_camera`` (eye (0.3, 0, 0.6) looking at (-0.1, 0, 0.1),
field of view pi/2) rendered at ``render_size`` square (the paper: 224).
``info["objects"]``: the oracle table, rows [colour, shape, size, x, y, z] as the other
tasks': the cube (colour 0, its edge, its centre), the goal (colour 1, its diameter, its
centre) and the gripper (colour 2, its fingers' opening, the tool centre point).
``masks=True`` adds ``info["masks"]`` (4, H, W) from the renderer's segmentation:
background (table, ground, arm), the cube, the goal, the gripper (hand and fingers).
``pixels=False`` (comet.envs.simulator) steps without the camera, about 95% of a step.

Needs ``pip install 'comet-rl[maniskill]'`` and a Vulkan driver: on a CPU machine Mesa's
lavapipe from version 25 (Debian 12: bookworm-backports' ``mesa-vulkan-drivers``; the
Makefile's set-up installs it), on a GPU one NVIDIA's driver.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from comet.envs.simulator import SimulatorEnv
from comet.errors import CometError

MAX_STEPS = 50
CUBE, GOAL, GRIPPER = 0, 1, 2  # colour ids in the oracle table
GRIPPER_LINKS = ("panda_hand", "panda_leftfinger", "panda_rightfinger",
                 "panda_leftfinger_pad", "panda_rightfinger_pad")


def _maniskill():
    try:
        import mani_skill.envs  # noqa: F401  (registers PushCube-v1)
        import torch
    except ImportError as e:
        raise CometError("Cube Pushing needs ManiSkill3: pip install 'comet-rl[maniskill]' "
                         "(and a Vulkan driver: Mesa >= 25 on a CPU machine)") from e
    return torch


class CubePushingEnv(SimulatorEnv):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 20,
                "object_categories": {"colour": 3, "shape": 1}, "object_columns": 6,
                "pixels_optional": True}

    def __init__(self, render_size: int = 64, masks: bool = False, max_steps: int = MAX_STEPS,
                 render_mode: str | None = "rgb_array", pixels: bool = True):
        super().__init__(render_size, masks, max_steps, render_mode, pixels, table_rows=3)
        self.torch = _maniskill()
        self.action_space = gym.spaces.Box(-1.0, 1.0, (8,), np.float32)
        try:
            wrapped = gym.make(
                "PushCube-v1", num_envs=1,
                obs_mode="state" if not pixels else "rgb+segmentation" if masks else "rgb",
                control_mode="pd_joint_delta_pos", reward_mode="normalized_dense",
                sensor_configs={"width": self.render_size, "height": self.render_size},
                sim_backend="physx_cpu", render_backend="cpu")
        except RuntimeError as e:  # no usable Vulkan device
            raise CometError(f"ManiSkill could not start its renderer ({e}); it needs a Vulkan "
                             "driver: Mesa >= 25 (lavapipe) on a CPU machine") from e
        self.sim_env = wrapped.unwrapped  # its horizon and termination are applied here
        ids = self.sim_env.segmentation_id_map
        self.cube_id = next(i for i, a in ids.items() if a.name == "cube")
        self.goal_id = next(i for i, a in ids.items() if a.name == "goal_region")
        self.gripper_ids = np.array([i for i, a in ids.items() if a.name in GRIPPER_LINKS])

    # ----- gymnasium ------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        obs, _ = self.sim_env.reset(seed=int(self.np_random.integers(2**31)))
        self.steps = 0
        self._last = self._observe(obs)
        return self._last

    def step(self, action):
        action = np.asarray(action, np.float32)
        if action.shape != (8,) or not np.isfinite(action).all():
            raise ValueError(f"action must be 8 finite numbers, got {action!r}")
        obs, reward, _, _, info = self.sim_env.step(
            self.torch.from_numpy(np.clip(action, -1.0, 1.0))[None])
        self.steps += 1
        self._last = frame, own = self._observe(obs)
        success = bool(info["success"][0])
        truncated = not success and self.steps >= self.max_steps
        return frame, float(reward[0]), success, truncated, dict(own, is_success=success)

    # ----- state ------------------------------------------------------------------------
    def object_table(self) -> np.ndarray:
        env = self.sim_env
        fingers = env.agent.robot.get_qpos()[0, -2:].numpy()
        table = np.zeros((3, 6), np.float32)
        table[0] = [CUBE, 0, 2 * env.cube_half_size, *env.obj.pose.p[0].numpy()]
        table[1] = [GOAL, 0, 2 * env.goal_radius, *env.goal_region.pose.p[0].numpy()]
        table[2] = [GRIPPER, 0, fingers.sum(), *env.agent.tcp.pose.p[0].numpy()]
        return table

    def _frame(self) -> np.ndarray:
        # in its state mode ManiSkill renders its sensors only when asked, this way
        return self.sim_env._get_obs_sensor_data()["base_camera"]["rgb"][0].numpy()

    def _observe(self, obs: dict) -> tuple[np.ndarray, dict]:
        info = {"objects": self.object_table(), "is_success": False}
        if not self.pixels:
            return info["objects"].copy(), info
        camera = obs["sensor_data"]["base_camera"]
        frame = camera["rgb"][0].numpy()
        if self.return_masks:
            ids = camera["segmentation"][0, ..., 0].numpy()
            cube, goal = ids == self.cube_id, ids == self.goal_id
            gripper = np.isin(ids, self.gripper_ids)
            info["masks"] = np.stack([~(cube | goal | gripper), cube, goal, gripper])
        return frame, info

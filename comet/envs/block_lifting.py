"""Block Lifting (SPEC §2.2): Robosuite's ``Lift`` with one Panda arm. The cube stands
at the table's centre, unrotated, in every episode (the paper's "cube fixed"); the
robot's start is randomised by Robosuite's joint noise. An action is Box(-1, 1, (4,)):
the end effector's displacement (operational-space position control, Robosuite's
``OSC_POSITION``) and the gripper. Control at 20 Hz, 125 steps an episode, no early end.

Reward: Robosuite's own dense (shaped) reward, at most 1 a step: reaching 1 - tanh(10 d),
grasping 0.25, lifting 2.25, over 2.25 (the paper's metric is the return normalised by
104.6). ``info["is_success"]``: the cube's centre more than 0.04 m above the table
(Robosuite's ``_check_success``).

Observations: Robosuite's ``agentview`` camera rendered at ``render_size`` square
(the paper: 256, 224 to the encoder), turned right side up (MuJoCo's images are upside
down). ``info["objects"]``: the oracle table, rows [colour, shape, size, x, y, z] as the
other tasks': the cube (colour 0, its edge, its centre) and the gripper (colour 1, its
fingers' opening, the end effector's position), metres in the world frame.
``masks=True`` adds ``info["masks"]`` (3, H, W) from MuJoCo's segmentation: background
(table, walls, arm, pedestal), the cube, the gripper (hand and fingers).
``pixels=False`` (comet.envs.simulator) steps without the camera, about 85% of a step.

Needs ``pip install 'comet-rl[robosuite]'`` and then, as robosuite 1.5.2's metadata pins
numpy < 2 through an optional IK package, ``pip install --no-deps robosuite==1.5.2`` (the
Makefile's set-up does both). Rendering without a display uses EGL (``MUJOCO_GL=egl``,
Mesa's software renderer on a CPU machine, NVIDIA's EGL on a GPU one) unless MUJOCO_GL is
set.
"""

from __future__ import annotations

import os

import gymnasium as gym
import numpy as np

from comet.envs.simulator import SimulatorEnv
from comet.errors import CometError

MAX_STEPS = 125
CONTROL_FREQ = 20
CAMERA = "agentview"
CUBE, GRIPPER = 0, 1  # colour ids in the oracle table
LIFT_MARGIN = 0.04  # Robosuite's success test: cube centre above table + this


def _robosuite():
    os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported
    try:
        import robosuite
        from robosuite.controllers import load_part_controller_config
        from robosuite.controllers.composite.composite_controller_factory import (
            refactor_composite_controller_config,
        )
        from robosuite.utils.placement_samplers import UniformRandomSampler
    except ImportError as e:
        raise CometError("Block Lifting needs Robosuite: pip install 'comet-rl[robosuite]' "
                         "&& pip install --no-deps robosuite==1.5.2") from e
    controller = refactor_composite_controller_config(
        load_part_controller_config(default_controller="OSC_POSITION"), "Panda", ["right"])
    # the cube at the table's centre, unrotated, every episode
    fixed = UniformRandomSampler(
        name="FixedCube", x_range=[0, 0], y_range=[0, 0], rotation=0.0,
        ensure_object_boundary_in_range=False, ensure_valid_placement=True,
        reference_pos=np.array((0, 0, 0.8)), z_offset=0.01)
    return robosuite, controller, fixed


class BlockLiftingEnv(SimulatorEnv):
    metadata = {"render_modes": ["rgb_array"], "render_fps": CONTROL_FREQ,
                "object_categories": {"colour": 2, "shape": 1}, "object_columns": 6,
                "pixels_optional": True}

    def __init__(self, render_size: int = 64, masks: bool = False, max_steps: int = MAX_STEPS,
                 render_mode: str | None = "rgb_array", pixels: bool = True):
        super().__init__(render_size, masks, max_steps, render_mode, pixels, table_rows=2)
        robosuite, controller, fixed = _robosuite()
        self.action_space = gym.spaces.Box(-1.0, 1.0, (4,), np.float32)
        # seed 0 at construction: the cube's size (drawn once, in [0.02, 0.022] m per
        # half-edge) is the same in every process; episodes are seeded in reset
        self.sim_env = robosuite.make(
            "Lift", robots="Panda", controller_configs=controller, has_renderer=False,
            has_offscreen_renderer=True, use_camera_obs=self.pixels, camera_names=CAMERA,
            camera_heights=self.render_size, camera_widths=self.render_size,
            camera_segmentations="element" if self.return_masks else None,
            horizon=self.max_steps, ignore_done=True, reward_shaping=True, reward_scale=1.0,
            control_freq=CONTROL_FREQ, hard_reset=False, placement_initializer=fixed, seed=0)
        model = self.sim_env.sim.model
        names = [model.geom_id2name(i) or "" for i in range(model.ngeom)]
        self.cube_geoms = np.array([i for i, n in enumerate(names) if n.startswith("cube")])
        self.gripper_geoms = np.array([i for i, n in enumerate(names)
                                       if n.startswith("gripper0_")])

    # ----- gymnasium ------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        # Robosuite draws the robot's start noise from its env's generator
        self.sim_env.rng = np.random.default_rng(int(self.np_random.integers(2**63)))
        obs = self.sim_env.reset()
        self.steps = 0
        self._last = self._observe(obs)
        return self._last

    def step(self, action):
        action = np.asarray(action, np.float64)
        if action.shape != (4,) or not np.isfinite(action).all():
            raise ValueError(f"action must be 4 finite numbers, got {action!r}")
        obs, reward, _, _ = self.sim_env.step(np.clip(action, -1.0, 1.0))
        self.steps += 1
        self._last = frame, info = self._observe(obs)
        truncated = self.steps >= self.max_steps
        return frame, float(reward), False, truncated, dict(info, is_success=self.lifted())

    # ----- state ------------------------------------------------------------------------
    def cube_centre(self) -> np.ndarray:
        return np.array(self.sim_env.sim.data.body_xpos[self.sim_env.cube_body_id])

    def lifted(self) -> bool:
        return bool(self.sim_env._check_success())

    def object_table(self) -> np.ndarray:
        robot = self.sim_env.robots[0]
        data = self.sim_env.sim.data
        table = np.zeros((2, 6), np.float32)
        table[0] = [CUBE, 0, 2 * np.mean(self.sim_env.cube.size), *self.cube_centre()]
        fingers = data.qpos[robot._ref_gripper_joint_pos_indexes["right"]]
        eef = data.site_xpos[robot.eef_site_id["right"]]
        table[1] = [GRIPPER, 0, fingers[0] - fingers[1], *eef]
        return table

    def _frame(self) -> np.ndarray:
        s = self.render_size  # the camera observation's own call, then right side up
        return np.ascontiguousarray(
            self.sim_env.sim.render(camera_name=CAMERA, width=s, height=s)[::-1])

    def _observe(self, obs: dict) -> tuple[np.ndarray, dict]:
        info = {"objects": self.object_table(), "is_success": False}
        if not self.pixels:
            return info["objects"].copy(), info
        frame = np.ascontiguousarray(obs[f"{CAMERA}_image"][::-1])
        if self.return_masks:
            geoms = obs[f"{CAMERA}_segmentation_element"][::-1, :, 0]
            cube = np.isin(geoms, self.cube_geoms)
            gripper = np.isin(geoms, self.gripper_geoms)
            info["masks"] = np.stack([~(cube | gripper), cube, gripper])
        return frame, info

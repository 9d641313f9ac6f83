"""Defend The Line (SPEC §2.2): VizDoom's ``defend_the_line`` scenario. The agent stands
at one end of a corridor, demons and imps come at it and imps throw fireballs; +1 per
kill, -1 on death, and death ends the episode. The paper's metric is the cumulative
reward, normalised by 33.6.

Actions (Discrete(4), as VizDoom's own gymnasium id): 0 nothing, 1 turn left, 2 turn
right, 3 attack, each held for ``frame_skip`` tics. Observations: the screen (rendered at
``screen``, 160x120 by default) resized to ``render_size`` square (bilinear, antialiased).
An episode is truncated after ``max_steps`` steps; ``info["is_success"]`` says the agent
was alive at its end.

``info["objects"]``: the oracle table from the simulator's own state, one row per object,
``max_objects`` rows (MAX_OBJECTS by default), in the 2D tasks' columns [kind, shape, size,
x, y], extended where a 3D scene needs it. With more monsters and fireballs on the field
than rows, the nearest are kept. ``kind`` (the colour column) is 0 demon, 1 imp, 2 fireball, 3 the
agent (last row); -1 marks an empty row. Monsters and fireballs are placed egocentrically:
x is their bearing from the agent's heading, (bearing + 180) / 360, and y their distance,
d / 1000 clipped to [0, 1]; size is their on-screen height as a fraction of the screen
(0 off screen; the agent's is its weapon's). The agent's row holds its heading / 360 in x
and its health / 100 in y.
``masks=True`` adds ``info["masks"]`` (N + 1, H, W): background first, then one per
table row, from VizDoom's labels buffer (empty for objects off screen).

Needs ``pip install comet-rl[vizdoom]`` (VizDoom 1.3.2 from PyPI, which brings its own
Doom engine and scenario files).
"""

from __future__ import annotations

import math
import os
import tempfile

import gymnasium as gym
import numpy as np
import torch
import torch.nn.functional as F

from comet.errors import CometError

KINDS = ("Demon", "DoomImp", "DoomImpBall")  # then the agent
AGENT_KIND = len(KINDS)
MAX_OBJECTS = 16  # table rows: monsters and fireballs on the field at once, then the agent
MAX_STEPS = 2100
NORMALISER = 33.6  # the paper's
DISTANCE_SCALE = 1000.0
BUTTONS = ([0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1])  # none, left, right, attack


def _vizdoom():
    try:
        import vizdoom
    except ImportError as e:
        raise CometError("Defend The Line needs VizDoom: pip install 'comet-rl[vizdoom]'") from e
    return vizdoom


class DefendTheLineEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 35,
                "object_categories": {"colour": len(KINDS) + 1, "shape": 1}}

    def __init__(self, render_size: int = 64, masks: bool = False, max_steps: int = MAX_STEPS,
                 frame_skip: int = 4, screen: str = "RES_160X120",
                 render_mode: str | None = "rgb_array", max_objects: int = MAX_OBJECTS):
        if not isinstance(render_size, (int, np.integer)) or render_size < 16:
            raise ValueError(f"render_size must be an integer >= 16, got {render_size!r}")
        if max_steps < 1 or frame_skip < 1:
            raise ValueError(f"max_steps and frame_skip must be >= 1, got {max_steps}, "
                             f"{frame_skip}")
        if not isinstance(max_objects, (int, np.integer)) or max_objects < 2:
            raise ValueError(f"max_objects (table rows, the agent's included) must be an "
                             f"integer >= 2, got {max_objects!r}")
        vzd = _vizdoom()
        if not hasattr(vzd.ScreenResolution, screen):
            raise ValueError(f"unknown screen resolution {screen!r} (e.g. RES_160X120)")
        self.render_size, self.return_masks = int(render_size), bool(masks)
        self.max_steps, self.frame_skip = int(max_steps), int(frame_skip)
        self.max_objects = int(max_objects)
        self.render_mode = render_mode
        self.observation_space = gym.spaces.Box(0, 255, (self.render_size,) * 2 + (3,), np.uint8)
        self.action_space = gym.spaces.Discrete(len(BUTTONS))
        game = vzd.DoomGame()
        game.load_config(os.path.join(vzd.scenarios_path, "defend_the_line.cfg"))
        game.set_window_visible(False)
        # the engine writes its settings file; not into the caller's working directory
        game.set_doom_config_path(os.path.join(tempfile.gettempdir(), "comet_vizdoom.ini"))
        game.set_screen_resolution(getattr(vzd.ScreenResolution, screen))
        game.set_screen_format(vzd.ScreenFormat.RGB24)
        game.set_labels_buffer_enabled(True)
        game.set_objects_info_enabled(True)
        game.set_mode(vzd.Mode.PLAYER)
        game.init()
        self.game, self.vzd = game, vzd
        self.steps = 0
        self._last = None  # the last observation, info (the state once an episode ends)

    # ----- gymnasium ------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        # the engine's own RNG (monster moves, damage) from the env's, so that a seed
        # fixes the episode
        self.game.set_seed(int(self.np_random.integers(2**31 - 1)))
        self.game.new_episode()
        self.steps = 0
        self._last = self._observe()
        return self._last

    def step(self, action):
        if not self.action_space.contains(action):
            raise ValueError(f"action must be in [0, {self.action_space.n}), got {action!r}")
        reward = float(self.game.make_action(BUTTONS[int(action)], self.frame_skip))
        self.steps += 1
        terminated = self.game.is_episode_finished()
        truncated = not terminated and self.steps >= self.max_steps
        if not terminated:
            self._last = self._observe()
        obs, info = self._last  # a finished episode has no new state: its last frame
        info = dict(info, is_success=not self.game.is_player_dead() and not terminated)
        return obs, reward, terminated, truncated, info

    def render(self):
        return self._last[0] if self._last is not None else None

    def close(self) -> None:
        self.game.close()  # a second close is a no-op in VizDoom

    # ----- observation ------------------------------------------------------------------
    def _observe(self) -> tuple[np.ndarray, dict]:
        state = self.game.get_state()
        objects, ids = self.object_table(state)
        info = {"objects": objects, "is_success": False}
        obs = self._resize(state.screen_buffer, "bilinear")
        if self.return_masks:
            info["masks"] = self._masks(state, ids)
        return obs, info

    def _resize(self, image: np.ndarray, mode: str) -> np.ndarray:
        x = torch.from_numpy(np.ascontiguousarray(image))
        x = x.permute(2, 0, 1)[None].float() if x.ndim == 3 else x[None, None].float()
        kwargs = {"antialias": True, "align_corners": False} if mode == "bilinear" else {}
        y = F.interpolate(x, size=(self.render_size,) * 2, mode=mode, **kwargs)[0]
        y = y.round().clamp(0, 255).to(torch.uint8)
        return (y.permute(1, 2, 0) if image.ndim == 3 else y[0]).numpy()

    def object_table(self, state) -> tuple[np.ndarray, list[int]]:
        """(max_objects, 5) float32 (module docstring) and the simulator ids of its rows
        (-1 for empty ones)."""
        table = np.zeros((self.max_objects, 5), np.float32)
        table[:, 0] = -1
        ids = [-1] * self.max_objects
        player = next((o for o in state.objects if o.name == "DoomPlayer"), None)
        if player is None:
            raise CometError("VizDoom's state holds no DoomPlayer")
        heights = {lb.object_id: lb.height for lb in state.labels}
        screen_h = self.game.get_screen_height()
        others = [o for o in state.objects if o.name in KINDS]
        distance = {o.id: math.hypot(o.position_x - player.position_x,
                                     o.position_y - player.position_y) for o in others}
        if len(others) > self.max_objects - 1:  # the nearest, in the simulator's order
            kept = set(sorted(distance, key=distance.get)[:self.max_objects - 1])
            others = [o for o in others if o.id in kept]
        for row, o in enumerate(others):
            dx, dy = o.position_x - player.position_x, o.position_y - player.position_y
            bearing = math.degrees(math.atan2(dy, dx)) - player.angle
            bearing = (bearing + 180.0) % 360.0 - 180.0
            table[row] = (KINDS.index(o.name), 0, heights.get(o.id, 0) / screen_h,
                          (bearing + 180.0) / 360.0,
                          min(distance[o.id] / DISTANCE_SCALE, 1.0))
            ids[row] = o.id
        health = self.game.get_game_variable(self.vzd.GameVariable.HEALTH)
        table[-1] = (AGENT_KIND, 0, heights.get(player.id, 0) / screen_h,
                     (player.angle % 360.0) / 360.0,
                     float(np.clip(health / 100.0, 0.0, 1.0)))
        ids[-1] = player.id
        return table, ids

    def _masks(self, state, ids: list[int]) -> np.ndarray:
        # the labels resized once (nearest), then one comparison per row: the same masks
        # as resizing each, at one resize's cost
        labels = self._resize(state.labels_buffer, "nearest")
        value_of = {lb.object_id: lb.value for lb in state.labels}
        masks = np.zeros((self.max_objects + 1, *labels.shape), bool)
        for row, object_id in enumerate(ids):
            if object_id in value_of:
                masks[row + 1] = labels == value_of[object_id]
        masks[0] = ~masks[1:].any(0)
        return masks

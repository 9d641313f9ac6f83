"""``comet viz``: greedy episodes of a COMET run's checkpoint, drawn as the paper shows
them (SPEC §8):

  * slot maps: frames beside each slot's mask, each slot's causality scores printed
    over it;
  * the causality scores alpha (the sigmoid gates of the policy and value heads, SPEC
    §5) at every step, as a slot x time heat map;
  * true against predicted rollouts: from a few start points, the world model's
    imagined slots for the actions actually taken, k steps ahead, beside the real
    frames; drawn by the task's renderer from the predicted object table (oracle
    slots) or by the extractor's decoder (raw-pixel DINOSAUR and Slot Contrast);
  * one HTML page holding them, images inline.

The episodes are played by the run's own evaluator (an Actor over one environment), so
what is drawn is what the agent saw and did.
"""

from __future__ import annotations

import html
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from comet.config import load_config
from comet.envs import make_vector_env
from comet.envs.sprites import SHAPES, draw, to_uint8
from comet.errors import CometError
from comet.report.figures import pyplot
from comet.report.html import figure
from comet.report.html import head as page_head
from comet.report.slot_maps import slot_map_grid
from comet.slots.decoders import PatchPixels
from comet.slots.extractor import SlotExtractor
from comet.slots.oracle import FEATURES
from comet.train.actor import Actor
from comet.train.checkpoint import load_weights
from comet.train.config import TrainConfig
from comet.train.history import left_padded
from comet.train.run import Trainer


@dataclass
class Step:
    frame: np.ndarray  # (H, W, 3) uint8, what the agent saw
    state: np.ndarray  # (K, D) stored slots
    raw: torch.Tensor | None  # the extractor's slots (None for oracle slots)
    masks: np.ndarray | None  # (K', H, W) the env's segmentation (oracle slots), if any
    action: object = None  # what the agent did from here (None on the last frame)
    alpha_policy: np.ndarray | None = None  # (K,)
    alpha_value: np.ndarray | None = None


@dataclass
class Episode:
    steps: list[Step] = field(default_factory=list)
    success: bool = False


class _Recorder:
    """A vector env that keeps what its last reset or step returned."""

    def __init__(self, envs):
        self.envs = envs
        self.obs = self.info = None

    def __getattr__(self, name):
        return getattr(self.envs, name)

    def reset(self, **kwargs):
        self.obs, self.info = self.envs.reset(**kwargs)
        return self.obs, self.info

    def step(self, actions):
        out = self.envs.step(actions)
        self.obs, self.info = out[0], out[4]
        return out


def play(t: Trainer, episodes: int, seed: int = 0) -> list[Episode]:
    """Greedy episodes on one environment of the run's task, with every step's frame,
    slots, action and causality scores."""
    c = t.config
    kwargs = dict(c.env.kwargs)
    if t.states.extractor.input_kind == "objects":  # COMET runs only (write_viz checks)
        kwargs.setdefault("masks", True)  # the env's own segmentation for the slot maps
    rec = _Recorder(make_vector_env(c.env.task, 1, **kwargs))
    actor = Actor(rec, t.states, t.net, replace(c.search, num_simulations=c.eval.simulations),
                  c.acting.context_length, t.device, record=False, seed=seed)
    wm = t.net.world_model
    pending: dict = {}

    def on_search(result):  # before acting: the actor's current state is the root's
        states, actions, lengths = actor.root_inputs()
        with torch.no_grad():
            pred, _ = wm.initial_inference(t.net.encode(torch.as_tensor(states, device=t.device)),
                                           torch.as_tensor(actions, device=t.device),
                                           torch.as_tensor(lengths, device=t.device))
        branch = int(result.root_visits.argmax(1)[0])
        pending["action"] = (branch if result.root_actions is None
                             else result.root_actions[0, branch])
        for name in ("alpha_policy", "alpha_value"):
            a = getattr(pred, name)
            pending[name] = None if a is None else a[0].cpu().numpy()

    actor.on_search = on_search

    def step_record(obs, info, state, raw) -> Step:
        masks = info.get("masks")
        return Step(np.asarray(obs), state, raw, None if masks is None else masks[0])

    out = []
    try:
        actor.reset()
        for _ in range(episodes):
            ep = Episode()
            ep.steps.append(step_record(rec.obs[0], rec.info, actor.current[0],
                                        _row(actor.current_raw)))
            while True:
                finished, _ = actor.step(greedy=True)
                last = ep.steps[-1]
                last.action = pending["action"]
                last.alpha_policy, last.alpha_value = (pending["alpha_policy"],
                                                       pending["alpha_value"])
                if finished:
                    final = rec.info["final_info"]
                    masks = final.get("masks")
                    state, raw = t.states.encode(
                        rec.info["final_obs"][0][None],
                        None if final.get("objects") is None else final["objects"][:1],
                        prev=last.raw[None] if last.raw is not None else None,
                        first=np.zeros(1, bool))
                    ep.steps.append(Step(np.asarray(rec.info["final_obs"][0]), state[0],
                                         _row(raw), None if masks is None else masks[0]))
                    ep.success = finished[0].success
                    break
                ep.steps.append(step_record(rec.obs[0], rec.info, actor.current[0],
                                            _row(actor.current_raw)))
            out.append(ep)
    finally:
        rec.close()
    return out


def _row(raw):
    return None if raw is None else raw[0]


@torch.no_grad()
def imagine(t: Trainer, episode: Episode, start: int, horizon: int) -> np.ndarray:
    """The world model's slots (horizon, K, D) for the actions the agent took from step
    ``start``, fed its real history up to there."""
    c = t.config.acting.context_length
    steps = episode.steps
    first = max(0, start - c + 1)
    continuous = t.net.world_model.config.continuous
    act_shape = np.shape(steps[0].action) if continuous else ()
    states, actions, lengths = left_padded(
        [([s.state for s in steps[first:start]], [s.action for s in steps[first:start]],
          steps[start].state)], c, act_shape, np.float32 if continuous else np.int64)
    wm = t.net.world_model
    tokens = t.net.encode(torch.as_tensor(states, device=t.device))
    _, context = wm.initial_inference(tokens, torch.as_tensor(actions, device=t.device),
                                      torch.as_tensor(lengths, device=t.device))
    current, out = tokens[:, -1], []
    for j in range(horizon):
        action = torch.as_tensor(np.asarray(steps[start + j].action)[None], device=t.device)
        dynamics, _, context = wm.recurrent_inference(context, current, action)
        current = dynamics.next_slots
        out.append(current[0].cpu().numpy())
    return np.stack(out)


def oracle_image(slots: np.ndarray, size: int) -> np.ndarray:
    """Oracle slots (K, D) -> the frame the task's renderer draws from the object table
    they encode (colour and shape by argmax, a slot drawn where its presence > 0.5)."""
    image = np.zeros((size, size, 3), np.float32)
    for s in slots:
        if s[FEATURES - 1] <= 0.5:
            continue
        colour, shape = int(s[:4].argmax()), SHAPES[int(s[4:8].argmax())]
        draw(image, colour, shape, float(max(s[8], 0.01)), float(s[9]), float(s[10]))
    return to_uint8(image)


def decoded_image(t: Trainer, slots: np.ndarray) -> np.ndarray:
    """Stored slots of a raw-pixel feature extractor -> the image its decoder draws."""
    ext = t.states.extractor
    layout = t.states.layout
    raw = np.concatenate([slots[..., layout.vector] / layout.vector_scale,
                          slots[..., layout.position]], -1)
    with torch.no_grad():
        recon, _ = ext.decoder(torch.as_tensor(raw[None], dtype=torch.float32,
                                               device=t.device))
        image = ext.backbone.pixels(recon, ext.config.image_size)[0]
    return (image.clamp(0, 1).permute(1, 2, 0).cpu().numpy() * 255).astype(np.uint8)


def can_draw_rollouts(t: Trainer) -> str | None:
    """None where predicted slots can be drawn, else why not."""
    ext = t.states.extractor
    if ext.input_kind == "objects" or isinstance(getattr(ext, "backbone", None), PatchPixels):
        return None
    return f"the {ext.name} extractor's decoder does not reconstruct pixels"


def render_slots(t: Trainer, slots: np.ndarray, size: int) -> np.ndarray:
    if t.states.extractor.input_kind == "objects":
        return oracle_image(slots, size)
    return decoded_image(t, slots)


def slot_masks(t: Trainer, episode: Episode) -> np.ndarray:
    """(T, K, H, W) masks at frame resolution: the env's segmentation for oracle slots
    (background dropped: row k is object k, as slot k is), else the extractor's own masks
    of the slots the agent saw."""
    ext: SlotExtractor = t.states.extractor
    size = episode.steps[0].frame.shape[0]
    k = t.states.num_slots
    out = np.zeros((len(episode.steps), k, size, size), np.float32)
    for i, step in enumerate(episode.steps):
        if ext.input_kind == "objects":
            if step.masks is not None:
                m = step.masks[1:1 + k]
                out[i, :len(m)] = m
            continue
        with torch.no_grad():
            masks = ext.slot_masks(step.raw[None], None)
        if masks is None:  # masks from encode() only: encode the frame again, seeded
            prev = episode.steps[i - 1].raw[None] if i else None
            slots, attn = ext.encode(torch.as_tensor(step.frame[None], device=t.device), prev)
            masks = ext.slot_masks(slots, attn)
        masks = F.interpolate(masks.float(), size=(size, size), mode="nearest")
        out[i] = masks[0].cpu().numpy()
    return out


def draw_slot_maps(episode: Episode, masks: np.ndarray, path: Path, rows: int = 8) -> Path:
    """Up to ``rows`` steps spread over the episode; each slot's causality scores (p:
    policy, v: value) printed over its mask."""
    steps = np.unique(np.linspace(0, len(episode.steps) - 1, min(rows, len(episode.steps)))
                      .round().astype(int))
    labels = []
    for i in steps:
        s = episode.steps[i]
        labels.append([""] * masks.shape[1] if s.alpha_policy is None else
                      [f"p {p:.2f}\nv {v:.2f}" for p, v in zip(s.alpha_policy, s.alpha_value,
                                                             strict=True)])
    return slot_map_grid(np.stack([episode.steps[i].frame for i in steps]), masks[steps], path,
                         [f"t = {i}" for i in steps], labels)


def draw_alphas(episode: Episode, path: Path) -> Path:
    plt = pyplot()
    acted = [s for s in episode.steps if s.alpha_policy is not None]
    fig, axes = plt.subplots(1, 2, figsize=(9, 2.6), squeeze=False)
    for ax, name in zip(axes[0], ("alpha_policy", "alpha_value"), strict=True):
        grid = np.stack([getattr(s, name) for s in acted], 1)  # (K, T)
        im = ax.imshow(grid, aspect="auto", vmin=0, vmax=1, cmap="viridis",
                       interpolation="nearest")
        ax.set_title(f"{name} (causality score)", fontsize=8)
        ax.set_xlabel("step")
        ax.set_ylabel("slot")
        fig.colorbar(im, ax=ax)
    fig.tight_layout()
    return _save(fig, path)


def draw_rollouts(real: list[np.ndarray], predicted: list[np.ndarray], starts: list[int],
                  path: Path) -> Path:
    """For each start point: the real frames after it (top) and the imagined ones."""
    plt = pyplot()
    horizon = real[0].shape[0]
    fig, axes = plt.subplots(2 * len(starts), horizon, figsize=(1.4 * horizon, 2.9 * len(starts)),
                             squeeze=False)
    for r, start in enumerate(starts):
        for j in range(horizon):
            for row, images, what in ((2 * r, real[r], "real"), (2 * r + 1, predicted[r],
                                                                 "imagined")):
                ax = axes[row, j]
                ax.imshow(images[j])
                ax.set_xticks([])
                ax.set_yticks([])
                if j == 0:
                    ax.set_ylabel(f"{what}\nfrom t={start}", fontsize=7)
                if row == 2 * r:
                    ax.set_title(f"t = {start + j + 1}", fontsize=7)
    fig.tight_layout()
    return _save(fig, path)


def rollouts(t: Trainer, episode: Episode, horizon: int, count: int = 3):
    """(start points, real frames per start (h, H, W, 3), imagined ones): up to ``count``
    start points spread over the episode, each with ``horizon`` real steps after it."""
    last = len(episode.steps) - 1 - horizon
    if last < 0:
        return [], [], []
    starts = sorted(set(np.linspace(0, last, min(count, last + 1)).round().astype(int).tolist()))
    size = episode.steps[0].frame.shape[0]
    real, imagined = [], []
    for s in starts:
        real.append(np.stack([episode.steps[s + j + 1].frame for j in range(horizon)]))
        slots = imagine(t, episode, s, horizon)
        imagined.append(np.stack([render_slots(t, x, size) for x in slots]))
    return starts, real, imagined


def write_viz(run: str | Path, out: str | Path, step: int | None = None, episodes: int = 2,
              horizon: int = 5, seed: int = 0, progress: bool = True) -> Path:
    """Draws ``episodes`` greedy episodes of the run's checkpoint into OUT; returns the
    page OUT/viz.html."""
    from tqdm import tqdm

    run, out = Path(run), Path(out)
    if not (run / "config.yaml").is_file():
        raise CometError(f"{run} is not a training run (config.yaml is missing)")
    config = load_config(TrainConfig, run / "config.yaml")
    if config.algo != "comet":
        raise CometError(f"comet viz draws object slots; a {config.algo} run has none")
    if horizon < 1 or episodes < 1:
        raise CometError("--episodes and --horizon must be >= 1")
    t = Trainer(config, fit_slots=False)
    try:
        state, at = load_weights(run, t.device, step)
        t.load_state_dict(state)
        t.net.eval()
        played = play(t, episodes, seed)
        why_not = can_draw_rollouts(t)
        sections = []
        for i, ep in enumerate(tqdm(played, desc="viz", unit="episode", disable=not progress)):
            images = [("slot maps, with each slot's causality scores (p: policy, v: value)",
                       draw_slot_maps(ep, slot_masks(t, ep), out / f"ep{i}_slot_maps.png")),
                      ("causality scores over the episode",
                       draw_alphas(ep, out / f"ep{i}_alphas.png"))]
            note = ""
            starts, real, imagined = rollouts(t, ep, horizon) if why_not is None else ([], [], [])
            if starts:
                images.append((f"real against imagined, {horizon} steps ahead",
                               draw_rollouts(real, imagined, starts, out / f"ep{i}_rollouts.png")))
            else:
                note = (f"no rollout picture: {why_not}" if why_not else
                        f"no rollout picture: the episode is shorter than {horizon + 1} steps")
            sections.append((i, ep, images, note))
    finally:
        t.close()
    page = out / "viz.html"
    page.write_text(_page(run, at, sections))
    return page


def _page(run: Path, step: int, sections) -> str:
    e = html.escape
    parts = [page_head("COMET viz"), f"<h1>{e(str(run))} at {step} env steps</h1>"]
    for i, ep, images, note in sections:
        parts.append(f"<h2>episode {i}: {len(ep.steps) - 1} steps, "
                     f"{'success' if ep.success else 'no success'}</h2>")
        parts += [figure(title, png) for title, png in images]
        if note:
            parts.append(f"<p>{e(note)}</p>")
    parts.append("</body></html>")
    return "\n".join(parts)


def _save(fig, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    pyplot().close(fig)
    return path

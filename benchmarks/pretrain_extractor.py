"""Pretrain a CPU-sized slot extractor on RandomObjs (or a task's frames) and score it.

Collects RandomObjs scenes (or ``--task``'s random-policy frames) if the data file is
missing, pretrains with ``--config`` (``configs/slots/dinosaur_2d_cpu.yaml``; the
simulator tasks' is ``dinosaur_sim_cpu.yaml``) for at most ``--minutes``, then reports
  * FG-ARI on held-out scenes (a collection of the training frames' source with another
    seed);
  * the FG-ARI ceiling of the extractor's mask resolution: the score of the true
    segmentation averaged over each mask cell and resized as the metric resizes masks
    (4x4-pixel cells on 64x64 RandomObjs cap FG-ARI at about 0.84; masks decoded per
    pixel, as `pixel_masks: true` gives, have a ceiling of 1);
  and, for the 2D shape tasks only (RandomObjs and the four 2D tasks):
  * slot-order stability: along random-policy Object Goal episodes, encoded with
    temporal seeding, how often the slot that covers the agent at t covers it at t+1;
  * what the slots know: held-out accuracy of an MLP probe from the slot covering each
    Object Goal object to its colour and to its shape (comet/slots/probe.py). Without
    shape, a planner cannot tell the blue square from blue triangles and stars;
  * the wall time of each phase;
  * the same for the checkpoint of the best validation FG-ARI (``best_by_validation``).
Target (issue 5): FG-ARI >= 0.85 within 60 minutes on the 2-core machine; stability >= 95%.

    python benchmarks/pretrain_extractor.py [--minutes 60] [--frames 40000]
        [--task RandomObjs] [--config configs/slots/dinosaur_2d_cpu.yaml] [--out runs/pretrain_2d]

``--resume`` continues the pretraining run in --out for another ``--minutes``.
``--score-only`` scores the run in --out as it is, with the overrides applied to how it
infers (``restarts=4``, ``eval_iterations=5``), into ``score.json``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch
import torch.nn.functional as F

from comet.data.frames import collect, read_frames
from comet.envs import SHAPE_TASKS, make_env
from comet.slots import load_extractor
from comet.slots.metrics import fg_ari
from comet.slots.pretrain import PretrainOptions, pretrain
from comet.slots.probe import COLOUR, SHAPE, object_slots, probe_accuracy

CONFIG = Path(__file__).resolve().parents[1] / "configs" / "slots" / "dinosaur_2d_cpu.yaml"


def held_out_fg_ari(extractor, path: Path, scenes: int, task: str = "RandomObjs"
                    ) -> dict[str, float]:
    """FG-ARI of the extractor's masks and the ceiling of their resolution on ``task``'s
    frames collected with another seed than the training data's; where the extractor
    reports decoder masks, also of its Slot Attention maps (``_attention``)."""
    if not path.exists():
        collect(task, scenes, path, seed=12345, masks=True, progress=False)
    data = read_frames(path)
    frames, labels = torch.from_numpy(data["frames"]), torch.from_numpy(data["masks"]).long()
    onehot = F.one_hot(labels, int(labels.max()) + 1).permute(0, 3, 1, 2).float()
    sums: dict[str, float] = {}
    with torch.no_grad():
        for i in range(0, len(frames), 100):
            truth, n = labels[i:i + 100], len(labels[i:i + 100])
            kinds = extractor.segmentations(frames[i:i + 100])
            own = "decoder" if "decoder" in kinds else "attention"
            for kind, masks in kinds.items():
                name = "fg_ari" if kind == own else "fg_ari_attention"
                cell = labels.shape[-1] // masks.shape[-1]
                best = F.avg_pool2d(onehot[i:i + 100], cell)
                for key, value in ((f"{name}_held_out", fg_ari(truth, masks)),
                                   (f"{name}_ceiling_of_mask_resolution", fg_ari(truth, best))):
                    sums[key] = sums.get(key, 0.0) + value * n
    return {k: v / len(frames) for k, v in sums.items()}


def agent_slot_stability(extractor, episodes: int, seed: int = 0) -> float:
    """Fraction of steps where the slot holding most of the agent's pixels is unchanged."""
    env = make_env("ObjectGoal", masks=True)
    env.action_space.seed(seed)
    kept = total = 0
    with torch.no_grad():
        for e in range(episodes):
            obs, info = env.reset(seed=seed + e)
            slots, owner = None, None
            while True:
                slots, masks = extractor.encode(torch.from_numpy(obs[None]), slots)
                soft = extractor.slot_masks(slots, masks)
                agent = torch.from_numpy(info["masks"][-1]).float()[None, None]
                soft = torch.nn.functional.interpolate(soft, size=agent.shape[-2:],
                                                       mode="bilinear", align_corners=False)
                now = int((soft[0] * agent[0]).flatten(1).sum(1).argmax())
                if owner is not None:
                    kept += now == owner
                    total += 1
                owner = now
                obs, _, terminated, truncated, info = env.step(env.action_space.sample())
                if terminated or truncated:
                    break
    return kept / max(total, 1)


def score_run(out: Path, held_out: Path, args, overrides=()) -> dict:
    """Scores of the run's newest weights and, where pretraining kept them, of its best
    by validation FG-ARI (the training file's split)."""
    result = score(load_extractor(out / "run", overrides=overrides), held_out, args)
    best = out / "run" / "best.json"
    if best.is_file():
        result["best_by_validation"] = {**json.loads(best.read_text()), **score(
            load_extractor(out / "run" / "best.safetensors", overrides=overrides), held_out,
            args)}
    return result


def score(extractor, held_out: Path, args) -> dict[str, float]:
    result = held_out_fg_ari(extractor, held_out, args.held_out, args.task)
    if args.task not in SHAPE_TASKS:  # the probes and stability read Object Goal's
        return result                 # colours, shapes and agent
    slots, rows = object_slots(extractor)
    return {**result, "agent_slot_stability": agent_slot_stability(extractor, args.episodes),
            "colour_probe": probe_accuracy(slots, rows[:, COLOUR]),
            "shape_probe": probe_accuracy(slots, rows[:, SHAPE])}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=60.0)
    parser.add_argument("--frames", type=int, default=40_000)
    parser.add_argument("--out", default="runs/pretrain_2d")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--held-out", type=int, default=1000)
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--task", default="RandomObjs", help="where the training frames come from")
    parser.add_argument("--config", default=str(CONFIG), help="the extractor's config file")
    parser.add_argument("--precision", default="fp32", choices=["fp32", "bf16"],
                        help="bf16 autocast: 2x faster steps here, but slower learning")
    parser.add_argument("--steps", type=int, default=None,
                        help="total pretraining steps (default: the config's)")
    parser.add_argument("--resume", action="store_true")
    parser.add_argument("--score-only", action="store_true",
                        help="no training: score --out's run, overrides applied to inference")
    parser.add_argument("overrides", nargs="*", help="extractor config values")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    held_out = out / f"{args.task.lower()}_heldout.h5"
    if args.score_only:
        t0 = time.time()
        result = {**score_run(out, held_out, args, args.overrides),
                  "overrides": args.overrides, "eval_seconds": time.time() - t0}
        (out / "score.json").write_text(json.dumps(result, indent=2))
        print(json.dumps(result, indent=2))
        return
    data = out / f"{args.task.lower()}_train.h5"
    t0 = time.time()
    if not data.exists():
        collect(args.task, args.frames, data, seed=0, masks=True, progress=False)
    t_collect = time.time() - t0
    t0 = time.time()
    options = PretrainOptions(data=str(data), out=str(out / "run"), max_minutes=args.minutes,
                              eval_every=1000, checkpoint_every=1000, threads=args.threads,
                              steps=args.steps, precision=args.precision)
    pretrain("dinosaur", options, args.config, args.overrides, resume=args.resume,
             overwrite=not args.resume, progress=False)
    t_train = time.time() - t0
    steps = json.loads((out / "run" / "latest.json").read_text())["step"]
    t0 = time.time()
    result = {**score_run(out, held_out, args), "steps": steps,
              "train_minutes": t_train / 60, "collect_seconds": t_collect,
              "eval_seconds": time.time() - t0, "frames": args.frames, "task": args.task,
              "precision": args.precision,
              "config": Path(args.config).name, "overrides": args.overrides}
    (out / "result.json").write_text(json.dumps(result, indent=2))
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()

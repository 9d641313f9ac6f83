"""Where a trained Object Goal agent goes wrong: greedy episodes of a run's newest
checkpoint (or the one at ``--step``), read against the environment's true state.

    python benchmarks/probe_object_goal.py --run runs/learn_object_goal/extractor [--episodes 96]
        [--step 70000]

Prints (1) how episodes end (target, distractor, truncated) and, for each, how often the
last five actions moved the agent closer to the target; (2) by episode phase, how often
the search's prior, its root Q and its chosen action point toward the target, and how
often the chosen action pushes into a wall; (3) the root Q of the chosen action on each
kind of episode's last step (a true Q is 1 at a target contact and 0 at a distractor's:
does the model foresee the contact and what it is worth), with the reward it predicts;
(4) the
world model's one-step prediction of the agent's position (the slot nearest the agent,
read from the search's first expansion of the chosen action) against the true next
position, beside the error of the slots' own position reading; (5) the network's value at
each root, before search, against the discounted return its episode went on to get
(terminated episodes; the greedy policy's true value); (6) one step from a contact, how
well the slots' readings of the agent and the object tell which actions touch it (by the
environment's own contact rule) beside the reward the model predicts for each action.
Works for oracle slots and slot-position extractors.
"""

from __future__ import annotations

import argparse
from collections import defaultdict
from dataclasses import replace
from pathlib import Path

import numpy as np

from comet.config import load_config
from comet.envs.shapes2d import AGENT_BOUNDS, CONTACT_DISTANCE, MOVES
from comet.errors import CometError
from comet.slots.oracle import FEATURES
from comet.train.checkpoint import load_weights
from comet.train.config import TrainConfig
from comet.train.run import Trainer

PHASES = ((0, 5), (5, 15), (15, 10**9))
NEAR_MEANS = tuple(f"near: {what}, {touch}" for what in ("readings tell it", "predicted reward")
                   for touch in ("target contact", "distractor contact", "no contact"))


def slot_xy(states, slot_states) -> np.ndarray:
    """(..., K, D) stored states -> (..., K, 2) each slot's (x, y) in env coordinates."""
    if slot_states.extractor.input_kind == "objects":
        return states[..., FEATURES - 3:FEATURES - 1]  # oracle rows: [..., scale, x, y, 1]
    if not slot_states.layout.position_dims:
        raise CometError("the probe reads slot positions: oracle slots or an extractor "
                         "with slot_positions")
    # grid coordinates in [-1, 1], rows from the top of the image
    g = states[..., slot_states.layout.position]
    return np.stack([(g[..., 0] + 1) / 2, (1 - g[..., 1]) / 2], -1)


def move_effects(agent: np.ndarray, target: np.ndarray):
    """For each action: does it bring the agent closer to the target, is it blocked."""
    after = np.clip(agent + MOVES, *AGENT_BOUNDS)
    closer = np.linalg.norm(after - target, axis=1) < np.linalg.norm(agent - target) - 1e-9
    blocked = np.all(np.isclose(after, agent), axis=1)
    return closer, blocked


def contacts(agent: np.ndarray, obj: np.ndarray) -> np.ndarray:
    """For each action: does it bring the agent within contact distance of ``obj``."""
    after = np.clip(agent + MOVES, *AGENT_BOUNDS)
    return np.linalg.norm(after - obj, axis=1) < CONTACT_DISTANCE


class Probe:
    def __init__(self, trainer: Trainer):
        self.t = trainer
        self.actor = trainer.evaluator
        self.rows = defaultdict(list)  # per search and environment
        self.pending = {}  # env -> (predicted agent xy, blocked) for its next step
        # env -> the current episode's (closer, Q of the chosen action, network value,
        # predicted reward of the chosen action) per step
        self.trajectory = defaultdict(list)
        self.played = defaultdict(list)  # env -> the trajectories of its earlier episodes
        # (kind, last-5 closer fraction, and the last step's Q and reward)
        self.ends = []
        self.values = defaultdict(list)  # steps before the end, kind -> (value, return)
        self.actor.on_search = self.record

    def record(self, result) -> None:
        tree, search = result.tree, self.actor.search
        root_children = tree.children[:, 0]
        q = np.nan_to_num(tree.root_q(self.actor.search_config.discount), nan=-np.inf)
        choice = result.root_visits.argmax(1)  # the evaluator's greedy choice
        node_xy = slot_xy(search.node_slots.cpu().numpy(), self.t.states)  # (N, nodes, K, 2)
        for i, env in enumerate(self.actor.envs.envs):
            u = env.unwrapped
            agent, target = u.pos[-1].copy(), u.pos[u.target]
            closer, blocked = move_effects(agent, target)
            slot = np.linalg.norm(node_xy[i, 0] - agent, axis=1).argmin()
            if u.steps == 0:
                self.pending.pop(i, None)
                if self.trajectory[i]:
                    self.played[i].append(self.trajectory[i])
                self.trajectory[i] = []
            if i in self.pending:
                predicted, was_blocked = self.pending.pop(i)
                key = "blocked" if was_blocked else "free"
                self.rows[f"model error {key}"].append(np.linalg.norm(predicted - agent))
            self.rows["slot reading error"].append(np.linalg.norm(node_xy[i, 0, slot] - agent))
            c = choice[i]
            if root_children[i, c] >= 0:
                self.pending[i] = (node_xy[i, root_children[i, c], slot], bool(blocked[c]))
            self.near_contact(i, u, node_xy[i, 0], slot, tree)
            phase = next(p for p in PHASES if p[0] <= u.steps < p[1])
            for name, a in (("prior", tree.prior[i, 0].argmax()), ("Q", q[i].argmax()),
                            ("chosen", c)):
                self.rows[(phase, name)].append(closer[a])
            self.rows[(phase, "chance")].append(closer.mean())
            self.rows[(phase, "blocked")].append(blocked[c])
            node = root_children[i, c]
            reward = tree.reward[i, node] if node >= 0 else np.nan
            self.trajectory[i].append((closer[c], q[i, c], result.network_value[i], reward))

    def near_contact(self, i: int, u, xy: np.ndarray, slot: int, tree) -> None:
        """One step from a contact (the nearest object's centre within contact distance
        plus a step): can the slots' readings tell which actions touch it, and what
        reward does the search's first expansion of each action predict."""
        objects = u.pos[:u.num_static]
        j = np.linalg.norm(objects - u.pos[-1], axis=1).argmin()
        if np.linalg.norm(objects[j] - u.pos[-1]) >= CONTACT_DISTANCE + float(MOVES[0, 1]):
            return
        others = np.delete(np.arange(len(xy)), slot)
        read = xy[others[np.linalg.norm(xy[others] - objects[j], axis=1).argmin()]]
        self.rows["near: distance reading error"].append(abs(
            np.linalg.norm(read - xy[slot]) - np.linalg.norm(objects[j] - u.pos[-1])))
        true, told = contacts(u.pos[-1], objects[j]), contacts(xy[slot], read)
        kind = "target" if j == u.target else "distractor"
        for a in range(len(MOVES)):
            touch = f"{kind} contact" if true[a] else "no contact"
            self.rows[f"near: readings tell it, {touch}"].append(told[a] == true[a])
            node = tree.children[i, 0, a]
            if node >= 0:
                self.rows[f"near: predicted reward, {touch}"].append(tree.reward[i, node])

    def run(self, episodes: int) -> dict:
        finished = self.actor.greedy_episodes(episodes, self.t.config.acting.temperature)
        max_steps = self.actor.envs.envs[0].unwrapped.max_steps
        for i, trajectory in self.trajectory.items():  # episodes that ended on the last step
            self.played[i].append(trajectory)
        for ep in finished:  # each environment's episodes in the order played
            # one that touches a distractor on its very last step counts as truncated;
            # rare enough not to matter here
            kind = "target" if ep.success else \
                "truncated" if ep.length >= max_steps else "distractor"
            trajectory = self.played[ep.env].pop(0)
            assert len(trajectory) == ep.length
            closer, q, value, reward = zip(*trajectory, strict=True)
            self.ends.append((kind, np.mean(closer[-5:]), q[-1], reward[-1]))
            if kind != "truncated":
                discount = self.actor.search_config.discount
                for before, v in enumerate(value[::-1]):
                    true = discount**before if kind == "target" else 0.0
                    self.values[before, kind].append((v, true))
        return self.report()

    def report(self) -> dict:
        kinds = [k for k, *_ in self.ends]
        out = {"episodes": len(kinds)}
        for kind in ("target", "distractor", "truncated"):
            ends = [end[1:] for end in self.ends if end[0] == kind]
            columns = zip(*ends, strict=True) if ends else ([np.nan],) * 3
            out[kind] = (len(ends) / len(kinds), *(float(np.mean(x)) for x in columns))
        pairs = np.array([p for x in self.values.values() for p in x]).reshape(-1, 2)
        out["value fit"] = (float(np.abs(pairs[:, 0] - pairs[:, 1]).mean()),
                            float(np.corrcoef(pairs.T)[0, 1]), len(pairs))
        for (before, kind), x in self.values.items():
            if before < 4:
                v, true = np.array(x).T
                out[("value", before, kind)] = (float(v.mean()), float(true.mean()), len(v))
        for phase in PHASES:
            out[phase] = {name: float(np.mean(self.rows[(phase, name)]))
                          for name in ("chance", "prior", "Q", "chosen", "blocked")
                          if self.rows[(phase, name)]} | {"n": len(self.rows[(phase, "chosen")])}
        for name in ("model error free", "model error blocked", "slot reading error",
                     "near: distance reading error"):
            x = self.rows[name]
            out[name] = (float(np.median(x)) if x else np.nan, len(x))
        for name in NEAR_MEANS:
            x = self.rows[name]
            out[name] = (float(np.mean(x)) if x else np.nan, len(x))
        return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", required=True, help="a run directory (with config.yaml)")
    parser.add_argument("--episodes", type=int, default=96)
    parser.add_argument("--simulations", type=int, default=None)
    parser.add_argument("--step", type=int, default=None, help="default: the newest checkpoint")
    args = parser.parse_args()
    out = Path(args.run)
    if not (out / "config.yaml").is_file():
        raise SystemExit(f"{out} is not a training run (config.yaml is missing)")
    config = load_config(TrainConfig, out / "config.yaml")
    if config.env.task != "ObjectGoal":
        raise SystemExit(f"the probe reads Object Goal's state; this run's task is "
                         f"{config.env.task}")
    if args.simulations is not None:
        config = replace(config, eval=replace(config.eval, simulations=args.simulations))
    t = Trainer(config, fit_slots=False)
    state, step = load_weights(out, t.device, args.step)
    t.load_state_dict(state)
    r = Probe(t).run(args.episodes)
    print(f"{out} at {step} env steps, {r['episodes']} greedy episodes, "
          f"{config.eval.simulations} simulations")
    print("episode end    share  last-5 actions closer  last step: Q  reward")
    for kind in ("target", "distractor", "truncated"):
        share, last5, q, reward = r[kind]
        print(f"{kind:<12} {share:7.3f}  {last5:21.3f} {q:15.3f} {reward:7.3f}")
    print("steps      searches  closer: chance  prior      Q  chosen   chosen blocked")
    for lo, hi in PHASES:
        p = r[(lo, hi)]
        span = f"{lo}-{hi}" if hi < 10**9 else f"{lo}+"
        c, pr, q, ch, bl = (p.get(k, np.nan) for k in ("chance", "prior", "Q", "chosen",
                                                         "blocked"))
        print(f"{span:<10} {p['n']:8d}  {c:14.3f} {pr:6.3f} {q:6.3f} {ch:7.3f} {bl:16.3f}")
    step = float(np.linalg.norm(MOVES[0]))
    print(f"agent position, median error in env units (a step is {step}):")
    for name in ("model error free", "model error blocked", "slot reading error"):
        print(f"  {name:<20} {r[name][0]:.4f}  (n={r[name][1]})")
    name = "near: distance reading error"
    print(f"one step from a contact: median error of the agent-object distance the slots "
          f"read {r[name][0]:.4f} (n={r[name][1]}), and means:")
    for name in NEAR_MEANS:
        print(f"  {name[6:]:<38} {r[name][0]:.3f}  (n={r[name][1]})")
    err, corr, n = r["value fit"]
    print(f"network value at the roots against the discounted return (terminated episodes, "
          f"n={n}): mean |error| {err:.3f}, correlation {corr:.3f}")
    for before in range(4):
        for kind in ("target", "distractor"):
            if ("value", before, kind) in r:
                v, true, n = r[("value", before, kind)]
                print(f"  {before + 1} step(s) before a {kind} contact: value {v:.3f}, "
                      f"true {true:.3f} (n={n})")


if __name__ == "__main__":
    main()

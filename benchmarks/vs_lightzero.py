"""Our UniZero against LightZero 0.2.0's on CartPole-v1, side by side in one invocation:
the same settings (LightZero's stock CartPole sizes: 2 layers, 2 heads, embedding 64,
context 4 steps; 8 collector envs, 50 simulations, batch 64, replay ratio 0.25, one
torch thread: configs/cpu/unizero_cartpole_lightzero.yaml), rounds alternating ours and
theirs, per-round and median ratios of

(a) env steps/s in each library's real collection loop (search and env included);
(b) equal batch: 8 roots, 50 simulations, roots per CPU-second of one search call
    (ours: the collector's act; theirs: ``policy.collect_mode.forward``);
(c) learner iterations/s at batch 64, replay sampling included.

Targets (issue 26): (a) >= 10x, (b) >= 4x, (c) >= 3x. Each round prints the load average.
For (b) and (c) both sides also count their FLOPs (torch's FLOP counter: one search
call, one learner iteration); with a float32 GEMM's GFLOP/s measured on the same thread,
the last lines print how fast ours could be if it ran at that peak, and so the largest
ratio these FLOPs allow against LightZero's measured speed.
LightZero runs in its own venv, PEER (it pins numpy < 2; benchmarks/lightzero_speed.py
is its half). Its install, about 4 minutes (a plain ``pip install lightzero`` pulls a
CUDA torch):

    python3 -m venv PEER && PEER/bin/pip install torch==2.13.0
    PEER/bin/pip install --no-deps lightzero==0.2.0 DI-engine==0.5.3
    PEER/bin/pip install 'yapf==0.29.0' 'gym==0.25.1' 'numpy<2,>=1.24.1' \\
        'DI-treetensor>=0.4.0' 'DI-toolkit>=0.1.0' trueskill 'tensorboardX>=2.2' \\
        'wandb<=0.19.0' matplotlib 'easydict>=1.9' pyyaml enum-tools cloudpickle hickle \\
        tabulate 'click>=7.0.0' 'flask<=2.0.3' 'werkzeug<=2.0.3' requests responses \\
        URLObject pynng sniffio redis 'mpire>=2.3.5' einops 'gymnasium[atari]==0.28.0' \\
        pympler minigrid moviepy pytest line_profiler xxhash openai 'torch==2.13.0'

    python benchmarks/vs_lightzero.py --peer-venv PEER [--rounds 3] [--compile]

``--compile`` trains ours with ``compile=true`` (the search's network step through
torch.compile); its compile falls in the warm-up steps, before the timed ones.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch
from throughput import collection_rate, gemm_peak, gflops, learner_rate, learner_step

from comet.config import load_config
from comet.mcts.world_model_search import WorldModelSearch
from comet.train.config import TrainConfig
from comet.train.run import Trainer

HERE = Path(__file__).resolve().parent
SETTINGS = HERE.parent / "configs/cpu/unizero_cartpole_lightzero.yaml"
KEYS = {"env_steps_per_s": ("(a) real loop, env steps/s", 10.0),
        "roots_per_cpu_s": ("(b) equal batch, roots/CPU-s", 4.0),
        "learner_it_per_s": ("(c) learner it/s, batch 64", 3.0)}


def eager_gflops(trainer: Trainer) -> tuple[float, float]:
    """GFLOPs of one search call and one learner iteration, counted on eager copies of the
    compiled steps (the same networks): a compiled function called under the FLOP
    counter's dispatch mode runs eagerly from then on, in this process, which made every
    later round of ours about 3x slower."""
    actor, learner = trainer.collector, trainer.learner
    compiled = actor.search, learner.encode, learner.target_encode
    c = trainer.config
    actor.search = WorldModelSearch(trainer.net.world_model, c.search.num_simulations,
                                    c.search.num_sampled_actions, actor.generator)
    learner.encode, learner.target_encode = trainer.net.encode, learner.target.encode
    try:
        return (gflops(lambda: actor.act(False, c.acting.temperature)),
                gflops(lambda: learner_step(trainer)))
    finally:
        actor.search, learner.encode, learner.target_encode = compiled


def ours(args) -> dict[str, float]:
    torch.manual_seed(0)
    compile_flag = f"compile={str(args.compile).lower()}"
    trainer = Trainer(load_config(TrainConfig, SETTINGS, [compile_flag]))
    try:
        rate = collection_rate(trainer, args.warmup, args.steps)
        actor = trainer.collector  # warm: every env has its history
        tic = time.process_time()
        for _ in range(args.forward_calls):
            actor.act(False, trainer.config.acting.temperature)
        cpu = (time.process_time() - tic) / args.forward_calls
        seconds = learner_rate(trainer, args.learner_steps)
        forward_gflop, learner_gflop = eager_gflops(trainer)
    finally:
        trainer.close()
    return {"env_steps_per_s": rate["env_steps_per_s"], "roots_per_cpu_s": actor.num_envs / cpu,
            "learner_it_per_s": 1.0 / seconds, "forward_gflop": forward_gflop,
            "learner_gflop": learner_gflop}


def peer(args) -> dict[str, float]:
    python = Path(args.peer_venv) / "bin/python"
    with tempfile.TemporaryDirectory() as out:
        done = subprocess.run(
            [str(python), str(HERE / "lightzero_speed.py"), "--steps", str(args.peer_steps),
             "--forward-calls", str(args.forward_calls), "--out", str(Path(out) / "run")],
            cwd=out, env={**os.environ, "PYTHONPATH": str(HERE), "OMP_NUM_THREADS": "1"},
            capture_output=True, text=True)
    lines = [x for x in done.stdout.splitlines() if x.startswith("{")]
    if done.returncode or not lines:
        sys.exit(f"LightZero's run failed (exit {done.returncode}):\n{done.stderr[-3000:]}")
    return json.loads(lines[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--peer-venv", required=True, help="LightZero 0.2.0's venv")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--steps", type=int, default=30, help="our collector steps (x 8 envs)")
    parser.add_argument("--warmup", type=int, default=10)
    parser.add_argument("--learner-steps", type=int, default=30)
    parser.add_argument("--forward-calls", type=int, default=10)
    parser.add_argument("--peer-steps", type=int, default=1500, help="env steps of its run")
    parser.add_argument("--compile", action="store_true", help="ours with compile=true")
    args = parser.parse_args()
    if not (Path(args.peer_venv) / "bin/python").is_file():
        sys.exit(f"no venv at {args.peer_venv}: its install is in this script's docstring")
    torch.set_num_threads(1)
    print("UniZero on CartPole-v1, 8 envs, 50 simulations, batch 64, one torch thread"
          + (", ours compiled" if args.compile else ""))
    ratios: dict[str, list[float]] = {k: [] for k in KEYS}
    rounds = []  # LightZero's results of each round
    for r in range(args.rounds):
        # alternate which goes first, so that a drift in the machine's load cancels
        order = (ours, peer) if r % 2 == 0 else (peer, ours)
        results, loads = {}, {}
        for fn in order:
            results[fn.__name__] = fn(args)
            loads[fn.__name__] = os.getloadavg()[0]
        rounds.append(results["peer"])
        print(f"round {r + 1} (load {loads['ours']:.1f} during ours, "
              f"{loads['peer']:.1f} during LightZero's)")
        for key, (label, _) in KEYS.items():
            a, b = results["ours"][key], results["peer"][key]
            ratios[key].append(a / b)
            print(f"  {label:30s} ours {a:8.2f}  LightZero {b:8.2f}  ratio {a / b:5.2f}x")
    print("median ratios (target):")
    for key, (label, target) in KEYS.items():
        m = statistics.median(ratios[key])
        print(f"  {label:30s} {m:5.2f}x (>= {target:g}x: {'met' if m >= target else 'not met'})")
    peak = gemm_peak()
    print(f"arithmetic bounds (last round's FLOPs; a 512 x 512 GEMM runs at {peak:.1f} GFLOP/s "
          f"here, load {os.getloadavg()[0]:.1f}):")
    for key, flop_key, unit, per_call in (("roots_per_cpu_s", "forward_gflop", "roots/CPU-s", 8),
                                          ("learner_it_per_s", "learner_gflop", "it/s", 1)):
        a, b = results["ours"], results["peer"]
        if b.get(flop_key) is None:
            continue
        best = per_call * peak / a[flop_key]
        print(f"  {KEYS[key][0]:30s} GFLOP per call: ours {a[flop_key]:.3f}, LightZero "
              f"{b[flop_key]:.3f}; ours at {a[flop_key] * a[key] / per_call:.1f} GFLOP/s "
              f"now, at the peak {best:.1f} {unit}: at most "
              f"{best / statistics.median(r[key] for r in rounds):.1f}x LightZero's")


if __name__ == "__main__":
    main()

"""LightZero 0.2.0's UniZero speed on CartPole-v1 at the peer settings (those of
benchmarks/lightzero_cartpole.py), the peer half of benchmarks/vs_lightzero.py. Runs only
inside LightZero's own venv (../shared/reference/lightzero_peer.md), which cannot import
comet. Prints one JSON line:

* ``env_steps_per_s``: env steps collected over the wall time inside its collector's
  ``collect`` (its real loop, search included; it waits for whole episodes, so fewer
  than 8 envs are active in most searches);
* ``roots_per_cpu_s``: equal batch, ``policy.collect_mode.forward`` on 8 observations
  (root inference plus a 50-simulation search), roots per CPU-second after warm-up;
* ``learner_it_per_s``: learner iterations at batch 64 over the wall time of replay
  sampling plus ``learner.train``;
* ``forward_gflop``, ``learner_gflop``: the FLOPs of one such forward call and of one
  learner iteration (its second, counted by torch's FLOP counter and left out of the
  timing), for the arithmetic bounds vs_lightzero.py prints.

    PEER/bin/python benchmarks/lightzero_speed.py --steps 1500 --out DIR
"""

import argparse
import json
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")


class Timer:
    """Adds up the wall seconds of every call of a method, patched onto its class, and
    how much ``count(obj)`` grew over the calls. With ``flops_call``, that call (0-based)
    runs under torch's FLOP counter instead (``self.flops``) and is not timed."""

    def __init__(self, cls, name: str, count=lambda obj: 0, flops_call: int | None = None):
        from torch.utils.flop_counter import FlopCounterMode

        self.seconds, self.calls, self.counted, self.flops = 0.0, 0, 0, None
        method = getattr(cls, name)

        def timed(obj, *args, **kwargs):
            if self.flops is None and flops_call is not None and self.calls == flops_call:
                counter = FlopCounterMode(display=False)
                with counter:
                    out = method(obj, *args, **kwargs)
                self.flops = counter.get_total_flops()
                return out
            before, tic = count(obj), time.perf_counter()
            try:
                return method(obj, *args, **kwargs)
            finally:
                self.seconds += time.perf_counter() - tic
                self.calls += 1
                self.counted += count(obj) - before

        setattr(cls, name, timed)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1500, help="env steps of the run")
    parser.add_argument("--forward-calls", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", required=True)
    args = parser.parse_args()

    import numpy as np
    import torch
    from ding.worker import BaseLearner
    from lightzero_cartpole import peer_config
    from lzero.entry import train_unizero
    from lzero.mcts import UniZeroGameBuffer
    from lzero.worker import MuZeroCollector

    torch.set_num_threads(1)
    collect = Timer(MuZeroCollector, "collect", count=lambda collector: collector.envstep)
    sample = Timer(UniZeroGameBuffer, "sample")
    learn = Timer(BaseLearner, "train", flops_call=1)
    # one evaluation episode (it evaluates before training starts), then never again
    policy = train_unizero(list(peer_config(args.out, 1, 10**9)), seed=args.seed,
                           max_env_step=args.steps)

    obs = torch.as_tensor(np.random.default_rng(0).normal(0, 0.1, (8, 4)), dtype=torch.float32)
    mask = [np.ones(2, np.float32) for _ in range(8)]

    def forward():  # after the warm-up calls, each with the last one's obs and actions
        policy.collect_mode.forward(obs, action_mask=mask, temperature=1.0, to_play=[-1] * 8,
                                    epsilon=0.0, ready_env_id=np.arange(8), timestep=[0] * 8)

    policy.collect_mode.reset(list(range(8)))
    for _ in range(3):
        forward()
    tic = time.process_time()
    for _ in range(args.forward_calls):
        forward()
    cpu = (time.process_time() - tic) / args.forward_calls
    from torch.utils.flop_counter import FlopCounterMode

    counter = FlopCounterMode(display=False)
    with counter:
        forward()
    print(json.dumps({
        "env_steps_per_s": collect.counted / collect.seconds,
        "roots_per_cpu_s": 8 / cpu,
        # the counted iteration's replay sample was timed: one sample's mean time per call
        "learner_it_per_s": learn.calls / (sample.seconds * learn.calls / sample.calls
                                           + learn.seconds),
        "forward_gflop": counter.get_total_flops() / 1e9,
        "learner_gflop": None if learn.flops is None else learn.flops / 1e9,
        "env_steps": collect.counted, "learner_iterations": learn.calls}))


if __name__ == "__main__":
    main()

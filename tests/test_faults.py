"""Faults a user meets at the command line: each gives a message and exit status 2, never
a traceback (docs/reliability.md)."""

import json

import numpy as np
import pytest
import torch
from safetensors.torch import save_file

from comet.cli import main
from comet.errors import CometError
from comet.slots.checkpoint import METADATA_KEY, load_extractor


def run(capsys, *args) -> tuple[int, str]:
    code = main(list(args))
    return code, capsys.readouterr().err


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks a machine without CUDA")
def test_cuda_where_there_is_none_is_a_message_in_every_command(tmp_path, capsys):
    for args in (["pretrain", "--extractor", "dinosaur", "--data", str(tmp_path / "x.h5"),
                  "--out", str(tmp_path / "p"), "--device", "cuda"],
                 ["slots", "show", "--checkpoint", str(tmp_path), "--task", "ObjectGoal",
                  "--device", "cuda"],
                 ["train", "--out", str(tmp_path / "t"), "--device", "cuda"]):
        code, err = run(capsys, *args)
        assert code == 2 and "CUDA is not available" in err, (args, err)
    code, err = run(capsys, "train", "--out", str(tmp_path / "t2"), "--device", "gpu")
    assert code == 2 and "not a device torch knows" in err


def test_threads_on_busy_cores_are_warned_of_and_still_set(monkeypatch):
    import os
    import warnings

    import comet.errors as errors

    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1}, raising=False)
    before = torch.get_num_threads()
    # (busy cores sampled or None, the load average, threads, warned)
    cases = ((0.1, 9.0, 2, False), (0.4, 9.0, 2, False), (0.7, 0.0, 2, True),
             (1.9, 0.0, 1, False), (0.0, 0.0, 3, True),
             (None, 0.7, 2, False), (None, 1.0, 2, True))  # no /proc/stat: the load
    try:
        for busy, load, threads, warned in cases:
            monkeypatch.setattr(errors, "busy_cores", lambda cpus, busy=busy: busy)
            monkeypatch.setattr(os, "getloadavg", lambda load=load: (load, load, load))
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                errors.torch_threads(threads)
            assert torch.get_num_threads() == threads
            assert any("threads=1 is likely faster" in str(w.message) for w in caught) == warned
    finally:
        torch.set_num_threads(before)


FAULTS = """
import resource, sys, torch
from comet.errors import keep_freed_memory
if sys.argv[1] == "kept" and not keep_freed_memory():
    sys.exit(3)  # no glibc
def faults():
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(4):  # 40 MiB, past the largest threshold glibc maps blocks above
        torch.empty(10 * 2**20).fill_(1.0)
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before
# the heap settles over a varying number of blocks (small objects allocated beside a
# freed block split it, so the next one may come from fresh pages): the fewest of ten
print(min(faults() for _ in range(10)))
"""


def test_kept_freed_memory_is_reused_instead_of_faulted_in_again_for_each_large_tensor():
    import subprocess
    import sys

    runs = {mode: subprocess.run([sys.executable, "-c", FAULTS, mode], capture_output=True,
                                 text=True) for mode in ("default", "kept")}
    if runs["kept"].returncode == 3:
        pytest.skip("not glibc's malloc")
    default, kept = (int(runs[m].stdout) for m in ("default", "kept"))
    # by default each block is mapped anew and faulted in page by page (10,240 pages of
    # 4 KiB; at least 20 with 2 MiB huge pages); kept, the first block's pages serve all
    assert default >= 4 * 20 and kept * 10 <= default, (default, kept)


def test_busy_cores_counts_the_work_of_the_cores_asked_for_and_not_io_wait():
    from comet.errors import busy_cores

    #        user nice system idle iowait irq softirq steal
    first = ("cpu  0 0 0 0 0 0 0 0\n"
             "cpu0 100 0 50 300 0 0 0 0\n"
             "cpu1 10 0 10 500 0 0 0 0\n"
             "cpu2 0 0 0 100 0 0 0 0\nintr 1 2 3\n")
    # over the sample: cpu0 busy 60 + 20 + 10 + 10 of 100 jiffies (and 50 stolen), cpu1
    # waits on I/O for 80 of its 100, cpu2 idles
    second = ("cpu  0 0 0 0 0 0 0 0\n"
              "cpu0 160 0 70 300 0 10 10 50\n"
              "cpu1 15 5 20 500 80 0 0 0\n"
              "cpu2 0 0 0 200 0 0 0 0\nintr 1 2 3\n")

    def reader():
        texts = iter([first, second])
        return lambda: next(texts)

    assert busy_cores({0}, 0, reader()) == pytest.approx(1.0)
    assert busy_cores({1}, 0, reader()) == pytest.approx(0.2)
    assert busy_cores({0, 1}, 0, reader()) == pytest.approx(2 * 120 / 200)
    assert busy_cores(None, 0, reader()) == pytest.approx(3 * 120 / 300)

    def missing():
        raise FileNotFoundError("/proc/stat")

    assert busy_cores({0}, 0, missing) is None


def extractor_file(path, meta: str) -> None:
    save_file({"w": torch.zeros(1)}, str(path), metadata={METADATA_KEY: meta})


def test_corrupt_extractor_metadata_is_a_message(tmp_path):
    path = tmp_path / "e.safetensors"
    for meta, message in (("{not json", "not JSON"), ("[1, 2]", "lacks a name"),
                          (json.dumps({"name": "dinosaur", "config": {"backbone": "patches:0"}}),
                           "patch size must be a positive integer"),
                          (json.dumps({"name": "dinosaur", "config": {"backbone": "patches:x"}}),
                           "patch size must be a positive integer")):
        extractor_file(path, meta)
        with pytest.raises(CometError, match=message):
            load_extractor(path)


def test_extractor_metadata_asking_for_a_huge_model_is_refused_before_allocating(tmp_path):
    """The metadata's config is checked against the file's tensor shapes on the meta
    device: a slot_dim of 10^6 (terabytes of decoder) is a message at once, not an
    allocation."""
    import resource

    from comet.slots import build_extractor, save_extractor
    from comet.slots.checkpoint import read_metadata

    path = tmp_path / "small.safetensors"
    save_extractor(build_extractor("dinosaur", overrides=[
        "num_slots=3", "slot_dim=8", "image_size=64", "backbone=patches:16",
        "decoder_hidden=[16]"]), path)
    meta = read_metadata(path)
    from safetensors.torch import load_file

    tensors = load_file(str(path))
    meta["config"]["slot_dim"] = 10**6
    meta["config"]["decoder_hidden"] = [10**6]
    save_file(tensors, str(path), metadata={METADATA_KEY: json.dumps(meta)})
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    resource.setrlimit(resource.RLIMIT_AS, (8 * 2**30, hard))  # a real build would need TBs
    try:
        with pytest.raises(CometError, match=r"does not match its dinosaur config \(\d+ tensors"):
            load_extractor(path)
    finally:
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))


def test_collect_into_a_folder_that_cannot_be_made_is_a_message(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    code, err = run(capsys, "collect", "--task", "ObjectGoal", "--steps", "5", "--out",
                    str(blocker / "sub" / "x.h5"), "--quiet")
    assert code == 2 and "cannot create the folder" in err


def test_oracle_slots_refuse_ids_past_the_benchmarks(tmp_path):
    from comet.slots.oracle import OracleExtractor

    table = np.array([[[0, 1, 0.15, 0.5, 0.5], [7, 0, 0.15, 0.2, 0.2]]], np.float32)
    with pytest.raises(CometError, match=r"colour ids must be integers in \[0, 4\).* 7\.0"):
        OracleExtractor().encode(torch.as_tensor(table))
    table[0, 1, 0], table[0, 1, 1] = 1, -1
    with pytest.raises(CometError, match="shape ids"):
        OracleExtractor().encode(torch.as_tensor(table))


def test_oracle_slots_take_the_category_sizes_an_env_declares(tmp_path):
    """A custom env with ten colours: its metadata says so, the oracle one-hots ten, and
    an id past them is a message; without the declaration the benchmark's sizes hold."""
    import gymnasium as gym
    from test_train import tiny

    from comet.slots.oracle import OracleConfig, OracleExtractor
    from comet.train.run import Trainer

    class TenColours(gym.Env):
        metadata = {"render_modes": [], "object_categories": {"colour": 10, "shape": 2}}
        observation_space = gym.spaces.Box(0, 255, (16, 16, 3), np.uint8)
        action_space = gym.spaces.Discrete(2)

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            return self.observation_space.sample(), {"objects": self.table()}

        def table(self):
            return np.array([[9, 1, 0.2, 0.5, 0.5], [3, 0, 0.2, 0.1, 0.9]], np.float32)

        def step(self, action):
            return self.observation_space.sample(), 0.0, False, False, {"objects": self.table()}

    gym.register("test/TenColours-v0", entry_point=TenColours)
    t = Trainer(tiny("env.task=test/TenColours-v0", "slots.oracle_slot_dim=16",
                     short_episodes=False))
    c = t.states.extractor.config
    assert (c.colours, c.shapes, c.features) == (10, 2, 16)
    slots, _ = t.states.extractor.encode(torch.as_tensor(TenColours().table()[None]))
    assert slots[0, 0, 9] == 1 and slots[0, 0, 10 + 1] == 1 and slots[0, 1, 3] == 1
    assert slots[0, 0, 15] == 1 and slots[0, 2].abs().sum() == 0  # presence; padding
    t.close()
    with pytest.raises(CometError, match=r"colour ids must be integers in \[0, 10\), got"):
        OracleExtractor(OracleConfig(colours=10, shapes=2)).encode(
            torch.as_tensor([[[10, 0, 0.2, 0.5, 0.5]]], dtype=torch.float32))
    with pytest.raises(CometError, match="oracle_slot_dim >= 16"):
        OracleExtractor(OracleConfig.for_env(TenColours.metadata, 6, 8))
    with pytest.raises(CometError, match="names columns"):
        OracleConfig.for_env({"object_categories": {"size": 3}}, 6, 16)
    assert OracleConfig.for_env({}, 6, 16).colours == OracleConfig().colours


def test_an_env_that_raises_mid_episode_is_named_by_copy_and_step():
    import gymnasium as gym
    from test_train import tiny

    from comet.train.run import Trainer

    class Fragile(gym.Env):
        observation_space = gym.spaces.Box(0, 255, (16, 16, 3), np.uint8)
        action_space = gym.spaces.Discrete(2)

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            self.t, self.fragile = 0, seed == 1  # copy 1 (seeds are seed + i)
            return np.zeros((16, 16, 3), np.uint8), {}

        def step(self, action):
            self.t += 1
            if self.fragile and self.t == 3:
                raise RuntimeError("simulator lost its state")
            return np.zeros((16, 16, 3), np.uint8), 0.0, False, False, {}

    if "test/Fragile-v0" not in gym.registry:
        gym.register("test/Fragile-v0", entry_point=Fragile)
    t = Trainer(tiny("algo=unizero", "env.task=test/Fragile-v0", short_episodes=False))
    t.collector.step()
    t.collector.step()
    with pytest.raises(CometError, match=r"env copy 1 \(test/Fragile-v0\) raised at step 3 of "
                                         r"its episode: RuntimeError: simulator lost its state"):
        t.collector.step()
    t.close()

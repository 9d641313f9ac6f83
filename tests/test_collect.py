"""Random-policy datasets: round trip, masks, errors, and what survives a crash."""

import errno
import os
import signal
import subprocess
import sys
import time

import gymnasium as gym
import h5py
import numpy as np
import pytest

from comet.cli import main
from comet.data import frames as frames_mod
from comet.data.frames import collect, read_frames
from comet.envs import make_env
from comet.errors import CometError


def replay(task, data, seed, **env_kwargs):
    """Re-run the env on the dataset's actions and compare every row."""
    env = make_env(task, **env_kwargs)
    obs, _ = env.reset(seed=seed)
    episode = 0
    for t in range(len(data["actions"])):
        assert np.array_equal(data["frames"][t], obs), f"frame {t}"
        assert data["episode"][t] == episode
        obs, r, term, trunc, _ = env.step(int(data["actions"][t]))
        assert (data["rewards"][t], data["terminated"][t], data["truncated"][t]) == (r, term, trunc)
        if term or trunc:
            episode += 1
            obs, _ = env.reset()


def test_round_trip(tmp_path):
    out = tmp_path / "goal.h5"
    summary = collect("ObjectGoal", 700, out, seed=3, progress=False, chunk_steps=256)
    data = read_frames(out)
    assert summary["steps"] == 700 and data["attrs"]["complete"]
    assert data["attrs"]["task"] == "comet/ObjectGoal-v0" and data["attrs"]["num_steps"] == 700
    assert data["frames"].shape == (700, 64, 64, 3) and data["frames"].dtype == np.uint8
    assert data["objects"].shape == (700, 5, 5)
    assert "masks" not in data
    replay("ObjectGoal", data, seed=3)
    ends = data["terminated"] | data["truncated"]
    assert summary["episodes"] == ends.sum() and summary["episodes"] > 3
    # episode ids change exactly after an episode's last step
    assert np.array_equal(np.diff(data["episode"]) == 1, ends[:-1])
    # the stored actions are uniform over the four moves
    assert set(np.unique(data["actions"])) == {0, 1, 2, 3}
    # same seed, same file
    collect("ObjectGoal", 700, tmp_path / "again.h5", seed=3, progress=False)
    assert np.array_equal(read_frames(tmp_path / "again.h5")["frames"], data["frames"])


def test_masks_stored_as_labels(tmp_path):
    out = tmp_path / "objs.h5"
    collect("RandomObjs", 40, out, seed=0, progress=False)
    data = read_frames(out)
    assert data["masks"].shape == (40, 64, 64) and data["masks"].dtype == np.uint8
    env = make_env("RandomObjs")
    _, info = env.reset(seed=0)
    assert np.array_equal(data["masks"][0], info["masks"].argmax(axis=0))
    assert set(np.unique(data["masks"][0])) <= set(range(6))
    assert data["terminated"].all()  # one scene per step


def test_task_masks_option(tmp_path):
    collect("ObjectInteraction", 20, tmp_path / "p.h5", masks=True, progress=False)
    assert read_frames(tmp_path / "p.h5")["masks"].max() <= 5


def test_errors(tmp_path, monkeypatch):
    out = tmp_path / "x.h5"
    with pytest.raises(CometError, match="unknown task"):
        collect("ObjectGaol", 10, out, progress=False)
    with pytest.raises(CometError, match="steps"):
        collect("ObjectGoal", 0, out, progress=False)
    collect("ObjectGoal", 10, out, progress=False)
    with pytest.raises(CometError, match="exists.*--overwrite"):
        collect("ObjectGoal", 10, out, progress=False)
    collect("ObjectGoal", 20, out, overwrite=True, progress=False)
    assert read_frames(out)["attrs"]["num_steps"] == 20
    with pytest.raises(CometError, match="directory"):
        collect("ObjectGoal", 10, tmp_path, progress=False)
    with pytest.raises(CometError, match="does not exist"):
        read_frames(tmp_path / "missing.h5")
    (tmp_path / "junk.h5").write_bytes(b"not hdf5 at all")
    with pytest.raises(CometError, match="not a readable"):
        read_frames(tmp_path / "junk.h5")


def test_not_enough_disk_space(tmp_path, monkeypatch):
    usage = frames_mod.shutil.disk_usage(tmp_path)
    monkeypatch.setattr(frames_mod.shutil, "disk_usage",
                        lambda p: usage._replace(free=10 * 2**20))
    with pytest.raises(CometError, match="not enough disk space"):
        collect("ObjectGoal", 10_000, tmp_path / "big.h5", progress=False)


@pytest.mark.parametrize("failing_call", [5, 6, 7])
def test_disk_full_during_write_keeps_what_was_saved(tmp_path, monkeypatch, failing_call):
    """Each chunk opens two files (its part, then the index): the disk fills while the
    third chunk's part is written (5), while the index naming it is (6), or while the
    fourth chunk's part is written (7); whatever the index named stays readable, and the
    message says how much that is."""
    out = tmp_path / "full.h5"
    real_file = h5py.File
    calls = {"n": 0}

    def failing_file(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == failing_call:
            raise OSError(errno.ENOSPC, "No space left on device")
        return real_file(*args, **kwargs)

    monkeypatch.setattr(frames_mod.h5py, "File", failing_file)
    saved = {5: 200, 6: 200, 7: 300}[failing_call]
    with pytest.raises(CometError, match=f"disk full.* {saved} steps were saved"):
        collect("ObjectGoal", 1000, out, progress=False, chunk_steps=100)
    monkeypatch.undo()
    data = read_frames(out)
    assert data["attrs"]["num_steps"] == saved and not data["attrs"]["complete"]
    assert len(data["frames"]) == saved and data["episode"][0] == 0
    assert not list(tmp_path.glob("**/*.tmp"))  # nothing half-written left behind


def test_a_file_size_limit_keeps_the_dataset_whole(tmp_path):
    """The issue's case: ``ulimit -f 2048`` under ``comet collect --masks`` ended in a
    segmentation fault and a truncated file. Every part stays under the limit; the one
    file they would make does not, so the finished dataset stays as index and parts,
    complete, with a warning (HDF5 crashes on a write past the limit)."""
    import resource

    out = tmp_path / "x.h5"

    def limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (2048 * 1024, 2048 * 1024))

    proc = subprocess.run([sys.executable, "-m", "comet.cli", "collect", "--task", "ObjectGoal",
                           "--steps", "5000", "--masks", "--out", str(out), "--quiet"],
                          capture_output=True, text=True, preexec_fn=limit, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "file-size limit" in proc.stderr
    data = read_frames(out)
    assert data["attrs"]["num_steps"] == 5000 and data["attrs"]["complete"]
    assert len(data["frames"]) == len(data["masks"]) == 5000
    assert len(list(frames_mod.parts_dir(out).glob("*.h5"))) == 5  # 4 x 1024 + 904
    replay("ObjectGoal", {k: v[:300] for k, v in data.items() if k != "attrs"}, seed=0)


def test_a_collection_killed_before_its_first_chunk_says_so(tmp_path):
    out = tmp_path / "early.h5"
    frames_mod.parts_dir(out).mkdir()
    (frames_mod.parts_dir(out) / "000000.h5.tmp").write_bytes(b"half a part")
    with pytest.raises(CometError, match="no completed chunk"):
        read_frames(out)
    with pytest.raises(CometError, match="exists.*--overwrite"):
        collect("ObjectGoal", 10, out, progress=False)
    collect("ObjectGoal", 10, out, overwrite=True, progress=False)
    assert read_frames(out)["attrs"]["complete"] and not frames_mod.parts_dir(out).exists()


def test_hostile_or_broken_dataset_files_are_refused_with_a_message(tmp_path):
    def write(name, **datasets):
        path = tmp_path / name
        with h5py.File(path, "w") as f:
            for key, value in datasets.items():
                f[key] = value
            f.attrs["num_steps"] = 4
        return path

    good = dict(frames=np.zeros((4, 8, 8, 3), np.uint8), actions=np.zeros(4, np.int64),
                rewards=np.zeros(4, np.float32), terminated=np.zeros(4, bool),
                truncated=np.zeros(4, bool), episode=np.zeros(4, np.int64))
    assert len(read_frames(write("ok.h5", **good))["frames"]) == 4
    with pytest.raises(CometError, match="has no rewards"):
        read_frames(write("a.h5", **{k: v for k, v in good.items() if k != "rewards"}))
    with pytest.raises(CometError, match="does not hold the 4 steps"):
        read_frames(write("b.h5", **good | {"actions": np.zeros(2, np.int64)}))
    with pytest.raises(CometError, match="uint8"):
        read_frames(write("c.h5", **good | {"frames": np.zeros((4, 8, 8, 3), np.float64)}))
    huge = write("d.h5", **good)
    with h5py.File(huge, "a") as f:  # claims far more steps than it holds
        f.attrs["num_steps"] = 10**12
    with pytest.raises(CometError, match="does not hold"):
        read_frames(huge)
    # an index whose virtual datasets read another file on the machine
    elsewhere = write("secret.h5", **good)
    path = tmp_path / "sneaky.h5"
    with h5py.File(path, "w") as f:
        for key, value in good.items():
            layout = h5py.VirtualLayout(shape=value.shape, dtype=value.dtype)
            layout[:] = h5py.VirtualSource(str(elsewhere), key, shape=value.shape)
            f.create_virtual_dataset(key, layout)
        f.attrs["num_steps"] = 4
    with pytest.raises(CometError, match="outside its own sneaky.h5.parts"):
        read_frames(path)


def test_a_partial_dataset_without_its_parts_folder_says_what_is_missing(tmp_path):
    out = tmp_path / "partial.h5"
    gym.register("test/Explodes2-v0", entry_point=Explodes)
    with pytest.raises(RuntimeError, match="simulator crashed"):
        collect("test/Explodes2-v0", 1000, out, progress=False, chunk_steps=100)
    assert frames_mod.parts_dir(out).is_dir()  # partial: the index and its parts
    moved = tmp_path / "moved"
    moved.mkdir()
    os.replace(out, moved / out.name)
    with pytest.raises(CometError, match="part .* is missing"):
        read_frames(moved / out.name)


class Explodes(gym.Env):
    """Any gymnasium image env works as a task; this one fails after 250 steps."""

    observation_space = gym.spaces.Box(0, 255, (8, 8, 3), np.uint8)
    action_space = gym.spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = getattr(self, "t", 0)
        return np.full((8, 8, 3), self.t % 256, np.uint8), {}

    def step(self, action):
        self.t += 1
        if self.t > 250:
            raise RuntimeError("simulator crashed")
        return np.full((8, 8, 3), self.t % 256, np.uint8), 0.0, self.t % 30 == 0, False, {}


def test_crash_in_the_env_leaves_a_partial_readable_file(tmp_path):
    gym.register("test/Explodes-v0", entry_point=Explodes)
    out = tmp_path / "partial.h5"
    with pytest.raises(RuntimeError, match="simulator crashed"):
        collect("test/Explodes-v0", 1000, out, progress=False, chunk_steps=100)
    data = read_frames(out)
    assert data["attrs"]["num_steps"] == 250 and not data["attrs"]["complete"]
    assert np.array_equal(data["frames"][:, 0, 0, 0], np.arange(250) % 256)


def test_killed_collection_stays_readable(tmp_path):
    out = tmp_path / "killed.h5"
    proc = subprocess.Popen([sys.executable, "-m", "comet.cli", "collect", "--task", "ObjectGoal",
                             "--steps", "1000000", "--out", str(out), "--seed", "7", "--quiet"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 120
        while time.time() < deadline:
            time.sleep(0.2)
            try:
                with h5py.File(out, "r") as f:
                    if f.attrs.get("num_steps", 0) >= 2048:
                        break
            except (OSError, FileNotFoundError):
                continue
        else:
            pytest.fail("collection did not write two chunks in time")
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
    data = read_frames(out)
    n = data["attrs"]["num_steps"]
    assert n >= 2048 and n % frames_mod.CHUNK_STEPS == 0 and not data["attrs"]["complete"]
    assert len(data["frames"]) == n
    replay("ObjectGoal", {k: v[:1100] for k, v in data.items() if k != "attrs"}, seed=7)


def test_cli(tmp_path, capsys):
    help_text = subprocess.run([sys.executable, "-m", "comet.cli", "--help"], capture_output=True,
                               text=True, check=True).stdout
    assert "collect" in help_text and "tasks" in help_text
    out = tmp_path / "cli.h5"
    assert main(["collect", "--task", "ObjectGoal", "--steps", "50", "--out", str(out),
                 "--quiet"]) == 0
    assert "wrote 50 steps" in capsys.readouterr().out
    assert main(["collect", "--task", "ObjectGoal", "--steps", "50", "--out", str(out),
                 "--quiet"]) == 2
    assert "exists" in capsys.readouterr().err
    assert main(["collect", "--task", "Nope", "--steps", "5", "--out", str(tmp_path / "n.h5"),
                 "--quiet"]) == 2
    assert "unknown task 'Nope'" in capsys.readouterr().err
    assert main(["tasks"]) == 0
    assert "comet/PropertyComparison-v0" in capsys.readouterr().out


def test_collect_stops_at_a_non_finite_reward_with_a_message(tmp_path):
    import gymnasium as gym
    from test_train import NanReward

    from comet.data.frames import collect
    from comet.errors import NonFiniteError

    if "test/NanReward-v0" not in gym.registry:
        gym.register("test/NanReward-v0", entry_point=NanReward)
    with pytest.raises(NonFiniteError, match=r"non-finite reward \(nan\) at step 3 "):
        collect("test/NanReward-v0", 10, tmp_path / "x.h5", progress=False)

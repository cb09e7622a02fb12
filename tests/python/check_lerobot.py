"""A soccerdata LeRobot export read by LeRobot itself (lerobot 0.4.4, codebase v3.0).

    check_lerobot.py ROOT EXPECTED.json        load and compare (tests/lerobot.rs)
    check_lerobot.py ROOT --train STEPS OUT.json   a Diffusion Policy trained on it

EXPECTED.json is what soccerdata's own API gives for the dataset that was exported: every
tick's joint states and commands, orientation, roll and pitch and game state, windows at
chosen ticks, and which stored frame each row shows (the frames' RGB in raw files beside
it). LeRobotDataset must load the export offline and give the same rows, the same windows
through `delta_timestamps`, the same frames within the codec's loss, and statistics equal
to those LeRobot's own `compute_episode_stats` / `aggregate_stats` compute from the data.
"""

import json
import math
import sys
from pathlib import Path

import numpy as np
import torch

from lerobot.datasets.compute_stats import (
    aggregate_stats,
    auto_downsample_height_width,
    compute_episode_stats,
    get_feature_stats,
    sample_indices,
)
from lerobot.datasets.lerobot_dataset import CODEBASE_VERSION, LeRobotDataset

CAMERA = "observation.images.camera"
REPO = "local/soccerdata-export"
FPS = 50


def load(root, **kw):
    return LeRobotDataset(REPO, root=root, video_backend="pyav", **kw)


def column(ds, key):
    values = ds.hf_dataset.with_format(None)[key]
    return np.asarray(values)


def frames_of(episode, base):
    """The RGB frames soccerdata fed the encoder for one episode: (n, H, W, 3) uint8."""
    if episode["frames"] == 0:
        return None
    size = episode["size"]
    raw = np.fromfile(base / episode["frames_file"], dtype=np.uint8)
    return raw.reshape(episode["frames"], size, size, 3)


def shown(episode, frames, row):
    f = episode["frame_of_row"][row]
    if f < 0:
        return np.zeros(frames.shape[1:], dtype=np.uint8)
    return frames[f]


def psnr(a, b):
    mse = np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2)
    return math.inf if mse == 0 else 10 * math.log10(255.0**2 / mse)


def check(root, expected_path):
    expected = json.loads(Path(expected_path).read_text())
    base = Path(expected_path).parent
    ds = load(root)
    meta = ds.meta
    episodes = expected["episodes"]
    report = {}

    # The layout and the features.
    assert meta.info["codebase_version"] == CODEBASE_VERSION == "v3.0", meta.info
    assert meta.fps == FPS and meta.robot_type == expected["robot_type"], meta.info
    assert ds.num_episodes == len(episodes), (ds.num_episodes, len(episodes))
    assert len(ds) == sum(e["ticks"] for e in episodes), len(ds)
    names = expected["joints"]
    for key in ["observation.state", "action"]:
        assert meta.features[key]["shape"] == (20,) and meta.features[key]["names"] == names
    assert meta.features["observation.orientation"]["names"] == ["x", "y", "z", "w"]
    assert meta.features["observation.roll_pitch"]["names"] == ["roll", "pitch"]
    video = expected["video"]
    assert (CAMERA in meta.video_keys) == video, meta.video_keys
    if video:
        f = meta.features[CAMERA]
        assert f["dtype"] == "video" and f["shape"] == (480, 480, 3), f
        assert f["info"]["video.codec"] == "h264" and f["info"]["video.pix_fmt"] == "yuv420p"

    # Every row equals our ticks.
    state = np.stack(column(ds, "observation.state"))
    action = np.stack(column(ds, "action"))
    orientation = np.stack(column(ds, "observation.orientation"))
    roll_pitch = np.stack(column(ds, "observation.roll_pitch"))
    game = column(ds, "observation.game_state")
    ep_index = column(ds, "episode_index")
    frame_index = column(ds, "frame_index")
    timestamp = column(ds, "timestamp")
    start = 0
    for e, ep in enumerate(episodes):
        n = ep["ticks"]
        rows = slice(start, start + n)
        np.testing.assert_array_equal(state[rows], np.array(ep["state"], dtype=np.float32))
        np.testing.assert_array_equal(action[rows], np.array(ep["action"], dtype=np.float32))
        np.testing.assert_array_equal(orientation[rows], np.array(ep["orientation"], dtype=np.float32))
        np.testing.assert_array_equal(roll_pitch[rows], np.array(ep["roll_pitch"], dtype=np.float32))
        np.testing.assert_array_equal(game[rows], np.array(ep["game_state"]))
        assert (ep_index[rows] == e).all() and (frame_index[rows] == np.arange(n)).all()
        np.testing.assert_array_equal(timestamp[rows], (np.arange(n) / FPS).astype(np.float32))
        assert meta.episodes[e]["length"] == n
        # Each row's task is its game state's.
        tasks = [ds.meta.tasks.iloc[t].name for t in column(ds, "task_index")[rows]]
        assert all(f"({g})" in t for t, g in zip(tasks, ep["game_state_names"])), tasks[:3]
        start += n

    # Windows of 2 s of history and 1 s of future through delta_timestamps: the row before
    # our window's "now" is LeRobot's current frame.
    h, f = expected["history"], expected["target"]
    delta = {
        "observation.state": [k / FPS for k in range(-(h - 1), 1)],
        "action": [k / FPS for k in range(-(h - 1), f + 1)],
    }
    windowed = load(root, delta_timestamps=delta)
    checked = 0
    for e, ep in enumerate(episodes):
        for w in ep["windows"]:
            item = windowed[ep["from_index"] + w["tick"] - 1]
            st = item["observation.state"].numpy()
            ac = item["action"].numpy()
            np.testing.assert_array_equal(st, np.array(w["state"], dtype=np.float32).reshape(h, 20))
            np.testing.assert_array_equal(
                ac[:h], np.array(w["command_history"], dtype=np.float32).reshape(h, 20)
            )
            np.testing.assert_array_equal(ac[h:], np.array(w["target"], dtype=np.float32).reshape(f, 20))
            assert item["observation.state_is_pad"].tolist() == w["pad"], (e, w["tick"])
            assert not item["action_is_pad"][h:].any()
            checked += 1
    report["windows"] = checked

    # Every row's decoded frame against the frame we stored (the newest at or before it).
    if video:
        values = []
        for e, ep in enumerate(episodes):
            frames = frames_of(ep, base)
            for k in range(0, ep["ticks"], expected["frame_step"]):
                got = ds[ep["from_index"] + k][CAMERA]
                got = (got.permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)
                values.append(psnr(got, shown(ep, frames, k)))
        report["psnr_min"] = min(values)
        report["psnr_mean"] = float(np.mean([v for v in values if math.isfinite(v)]))
        report["frames_compared"] = len(values)
        assert report["psnr_min"] > expected["psnr_floor"], report

    # The statistics, as LeRobot computes them from the same data.
    numeric = {
        "observation.state": state,
        "action": action,
        "observation.orientation": orientation,
        "observation.roll_pitch": roll_pitch,
        "observation.game_state": game,
        "timestamp": timestamp,
        "frame_index": frame_index,
        "episode_index": ep_index,
        "index": column(ds, "index"),
        "task_index": column(ds, "task_index"),
    }
    per_episode = []
    start = 0
    for ep in episodes:
        n = ep["ticks"]
        data = {k: v[start : start + n] for k, v in numeric.items()}
        stats = compute_episode_stats(data, meta.features)
        if video:
            frames = frames_of(ep, base)
            # As sample_images does, but in float: LeRobot squares uint8 pixels, which wrap.
            imgs = np.stack(
                [
                    auto_downsample_height_width(shown(ep, frames, i).transpose(2, 0, 1))
                    for i in sample_indices(n)
                ]
            ).astype(np.float64)
            s = get_feature_stats(imgs, axis=(0, 2, 3), keepdims=True)
            stats[CAMERA] = {k: v if k == "count" else np.squeeze(v / 255.0, axis=0) for k, v in s.items()}
        per_episode.append(stats)
        start += n
    theirs = aggregate_stats(per_episode)
    ours = meta.stats
    assert set(ours) == set(theirs), (sorted(ours), sorted(theirs))
    worst = {}
    for key, s in theirs.items():
        span = np.asarray(s["max"], dtype=np.float64) - np.asarray(s["min"], dtype=np.float64)
        for stat, want in s.items():
            got = np.asarray(ours[key][stat], dtype=np.float64)
            want = np.asarray(want, dtype=np.float64)
            assert got.shape == want.shape, (key, stat, got.shape, want.shape)
            if stat.startswith("q"):
                # Quantiles read off a 5000-bin histogram: within two bins.
                tol = 2 * span / 5000 + 1e-6
            else:
                tol = 1e-5 * np.maximum(1.0, np.abs(want))
            err = np.abs(got - want)
            assert (err <= tol).all(), (key, stat, got, want)
            worst[f"{key}/{stat}"] = float(err.max())
    report["stats_checked"] = len(worst)
    print(json.dumps(report))


def train(root, steps, out):
    """A small Diffusion Policy trained on the export, from LeRobot's own factories."""
    from torch.utils.data import DataLoader

    from lerobot.datasets.factory import resolve_delta_timestamps
    from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig
    from lerobot.policies.factory import make_policy, make_pre_post_processors

    torch.manual_seed(0)
    meta = load(root).meta
    cfg = DiffusionConfig(
        device="cpu",
        n_obs_steps=2,
        horizon=16,
        n_action_steps=8,
        down_dims=(64, 128),
        resize_shape=(64, 64),
        crop_shape=(56, 56),
        # The clean actions as the target: its loss falls within tens of steps (epsilon's
        # sits near 1 for the first hundred; docs/lerobot.md has its longer curve).
        prediction_type="sample",
        pretrained_backbone_weights=None,
        num_train_timesteps=100,
        push_to_hub=False,
    )
    policy = make_policy(cfg, ds_meta=meta)
    pre, _ = make_pre_post_processors(cfg, dataset_stats=meta.stats)
    ds = load(root, delta_timestamps=resolve_delta_timestamps(cfg, meta))
    loader = DataLoader(ds, batch_size=8, shuffle=True, drop_last=True)
    opt = torch.optim.Adam(policy.parameters(), lr=1e-3)
    losses = []
    policy.train()
    while len(losses) < steps:
        for batch in loader:
            loss, _ = policy.forward(pre(batch))
            opt.zero_grad()
            loss.backward()
            opt.step()
            losses.append(loss.item())
            if len(losses) == steps:
                break
    Path(out).write_text(json.dumps({"losses": losses}))
    k = max(1, steps // 5)
    first, last = np.mean(losses[:k]), np.mean(losses[-k:])
    print(json.dumps({"first": first, "last": last}))
    assert last < 0.7 * first, losses


if __name__ == "__main__":
    if sys.argv[2] == "--train":
        train(sys.argv[1], int(sys.argv[3]), sys.argv[4])
    else:
        check(sys.argv[1], sys.argv[2])

"""Our trainer beside PyTorch with diffusers' schedulers, at equal budget (issue 47).

    python bench/diffusers_train.py DATASET OURS [--json]

OURS is a model directory `soccerdata train` wrote on DATASET (its resolved `config.json`,
`normalization.json` and `state.json`). This script trains the same network in PyTorch
(`bench/torch_reference.py`'s module tree, PyTorch's own initialisation) on the same run's
terms: the same windows through the Python package's loader (`soccerdata.Windows`, the
config's stride), the same split by recording and the same batches in the same order
(`Windows.split`, `Windows.epoch_order`, seeded by the run's seed), the same steps, batch
size, AdamW (betas 0.9/0.999, eps 1e-5 as burn's, the config's weight decay), warm-up and
cosine learning rate, per-parameter gradient-norm clip, EMA and loss weighting, the same
normalisation statistics. What differs is every line of the diffusion: diffusers'
`DDPMScheduler` (`squaredcos_cap_v2`, 1000 steps) noises, and torch draws the steps and
noise.

Then both models, ours loaded into the same PyTorch module, are scored the same way here:
DDIM through diffusers' `DDIMScheduler` (the config's steps, leading spacing, `x0` clipped
as the config says, `use_clipped_model_output=True` as ours) from the same noise on the
same 256 held-out windows (evenly spread, as `train`'s report takes them), sample MSE and
zero-order-hold MSE in rad^2. A gap between the two beyond run-to-run noise is a bug in one
of the two trainers.

Needs torch, diffusers, safetensors and an installed `soccerdata` (`pip install ./python`).
"""

import argparse
import copy
import json
import math
import sys
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

sys.path.insert(0, str(Path(__file__).resolve().parent))
import torch_reference as ref  # noqa: E402

import soccerdata  # noqa: E402
from diffusers import DDIMScheduler, DDPMScheduler  # noqa: E402

SCORE_WINDOWS = 256
SCORE_BATCH = 32


def learning_rate(base, warmup, total, step):
    """Linear warm-up, then cosine decay to 10% at `total` (ours, `train::learning_rate`)."""
    if step < warmup:
        return base * (step + 1) / warmup
    p = min((step - warmup) / max(total - warmup, 1), 1.0)
    return base * (0.1 + 0.9 * 0.5 * (1.0 + math.cos(math.pi * p)))


def ema_decay(decay, step):
    """The EMA's warm-up (ours and diffusers' `EMAModel`): 0 at the first step."""
    return 0.0 if step == 0 else min(decay, (1 + step) / (10 + step))


def loss_weight(weighting, prediction, snr, gamma):
    """Per-sample weights of the squared error, written on `x0` and divided by the SNR for
    the noise (ours, `Weighting::weight`)."""
    if weighting == "plain":
        return torch.ones_like(snr)
    on_x0 = snr.clamp(max=gamma) if weighting == "min_snr" else snr.clamp(1.0, max(gamma, 1.0))
    return on_x0 if prediction == "sample" else on_x0 / snr


class Normalised:
    """A batch of `soccerdata.Windows` as the network takes it, with the run's statistics."""

    def __init__(self, path):
        n = json.loads(Path(path).read_text())
        self.stats = {k: (torch.tensor(v["center"]), torch.tensor(v["scale"])) for k, v in n.items()}

    def apply(self, name, x):
        center, scale = self.stats[name]
        return (torch.from_numpy(np.asarray(x, dtype=np.float32)) - center) / scale

    def invert(self, name, x):
        center, scale = self.stats[name]
        return x * scale + center

    def inputs(self, b):
        return {
            "joint_state": self.apply("joint_state", b["joint_state"]),
            "commands": self.apply("command", b["joint_command_history"]),
            "rotation": self.apply("rotation", b["rotation"]),
            "game_state": torch.from_numpy(np.asarray(b["game_state"], dtype=np.int64)),
        }


def train(config, seed, windows, train_idx, norm, log_every):
    """The run of `config["train"]` in PyTorch; returns the weights it would save (the EMA's
    when the config keeps one) and the seconds it took."""
    m, tc = config["model"], config["train"]
    torch.manual_seed(seed)
    net = ref.SoccerDiffusion(m)
    net.train()
    ema = copy.deepcopy(net).eval() if tc["ema"] else None
    opt = torch.optim.AdamW(net.parameters(), lr=tc["lr"], betas=(0.9, 0.999), eps=1e-5,
                            weight_decay=tc["weight_decay"])
    ddpm = DDPMScheduler(num_train_timesteps=m["diffusion_steps"], beta_schedule="squaredcos_cap_v2",
                         prediction_type=m["prediction"])
    ab = ddpm.alphas_cumprod
    bs = tc["batch_size"]
    per_epoch = -(-len(train_idx) // bs)
    total = tc["epochs"] * per_epoch if tc["epochs"] else tc["max_steps"]
    began, step = time.perf_counter(), 0
    while step < total:
        order = soccerdata.Windows.epoch_order(train_idx, seed=seed, epoch=step // per_epoch)
        for k in range(0, len(order), bs):
            if step >= total:
                break
            b = windows.batch(order[k:k + bs])
            x0 = norm.apply("command", b["target"])
            t = torch.randint(0, m["diffusion_steps"], (x0.shape[0],))
            eps = torch.randn_like(x0)
            x_t = ddpm.add_noise(x0, eps, t)
            out = net.decode(net.encode(**norm.inputs(b)), x_t, t)
            truth = eps if m["prediction"] == "epsilon" else x0
            per_sample = ((out - truth) ** 2).mean(dim=(1, 2))
            snr = ab[t] / (1 - ab[t])
            w = loss_weight(m["weighting"], m["prediction"], snr, m["snr_gamma"])
            loss = (per_sample * w).sum() / x0.shape[0]
            opt.zero_grad(set_to_none=True)
            loss.backward()
            if tc["grad_clip"] > 0:
                for p in net.parameters():  # per parameter, as burn's `GradientClipping::Norm`
                    if p.grad is not None:
                        torch.nn.utils.clip_grad_norm_([p], tc["grad_clip"])
            for g in opt.param_groups:
                g["lr"] = learning_rate(tc["lr"], tc["warmup_steps"], total, step)
            opt.step()
            if ema is not None:
                d = ema_decay(tc["ema"], step)
                with torch.no_grad():
                    for e, p in zip(ema.parameters(), net.parameters()):
                        e.mul_(d).add_(p, alpha=1 - d)
            step += 1
            if log_every and step % log_every == 0:
                print(f"torch step {step}/{total} loss {loss.item():.5f}", file=sys.stderr, flush=True)
    return (ema if ema is not None else net).eval(), time.perf_counter() - began


def ddim(net, m, inputs, noise):
    """diffusers' DDIM from `noise` with the latents' keys and values computed once."""
    sched = DDIMScheduler(num_train_timesteps=m["diffusion_steps"], beta_schedule="squaredcos_cap_v2",
                          prediction_type=m["prediction"], clip_sample=m["clip_sample"] > 0,
                          clip_sample_range=m["clip_sample"] if m["clip_sample"] > 0 else 1.0,
                          set_alpha_to_one=True, steps_offset=0, timestep_spacing="leading")
    sched.set_timesteps(m["sample_steps"])
    memory = net.memory(net.encode(**inputs))
    x = noise
    for t in sched.timesteps:
        out = net.decode_with(memory, x, torch.full((x.shape[0],), int(t)))
        x = sched.step(out, t, x, eta=0.0, use_clipped_model_output=True).prev_sample
    return x


def wrap(a):
    """Angles into (-pi, pi] (ours, `sample::wrap_angle`)."""
    w = a - 2 * math.pi * torch.floor((a + math.pi) / (2 * math.pi))
    return torch.where(w <= -math.pi, w + 2 * math.pi, w)


def score(nets, m, windows, val_idx, norm):
    """Sample and hold MSE (rad^2) of each of `nets` on the same held-out windows and noise."""
    n = min(SCORE_WINDOWS, len(val_idx))
    spread = [val_idx[i * len(val_idx) // n] for i in range(n)]
    sums = {name: 0.0 for name in nets}
    hold, count = 0.0, 0
    with torch.inference_mode():
        for i in range(0, n, SCORE_BATCH):
            b = windows.batch(spread[i:i + SCORE_BATCH])
            target = torch.from_numpy(np.asarray(b["target"], dtype=np.float32))
            inputs = norm.inputs(b)
            g = torch.Generator().manual_seed(1000 + i)
            noise = torch.randn(target.shape, generator=g)
            for name, net in nets.items():
                x = ddim(net, m, inputs, noise)
                sums[name] += F.mse_loss(wrap(norm.invert("command", x)), target).item() * len(target)
            last = torch.from_numpy(np.asarray(b["joint_command_history"], dtype=np.float32))[:, -1:]
            hold += F.mse_loss(last.expand_as(target), target).item() * len(target)
            count += len(target)
    return {name: s / count for name, s in sums.items()}, hold / count, count


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("dataset")
    p.add_argument("ours", help="a model directory `soccerdata train` wrote on DATASET")
    p.add_argument("--log-every", type=int, default=500, help="training loss on stderr every N steps (0: never)")
    p.add_argument("--json", action="store_true")
    a = p.parse_args()
    torch.set_num_threads(2)
    ours_dir = Path(a.ours)
    config = json.loads((ours_dir / "config.json").read_text())
    state = json.loads((ours_dir / "state.json").read_text())
    m, tc = config["model"], config["train"]
    if m["use_images"]:
        sys.exit("diffusers_train.py: images are not part of this comparison (use_images: false)")
    seed = state["seed"]
    norm = Normalised(ours_dir / "normalization.json")
    ds = soccerdata.open(a.dataset)
    orientation = {"Quaternion": "quaternion", "AxisAngle": "axis-angle", "RollPitch": "roll-pitch",
                   "FiveD": "five-d"}[m["orientation"]]
    windows = soccerdata.Windows(ds, history=m["history"], target=m["target"], stride=tc["stride"],
                                 images=False, orientation=orientation, skip_still=tc["skip_still"])
    train_idx, val_idx = windows.split(validation=tc["validation"], seed=seed)
    names = [r["name"] for r in ds.recordings]
    held_out = sorted({names[windows.position(k)[0]] for k in val_idx})
    if held_out != sorted(state["validation_recordings"]):
        sys.exit(f"diffusers_train.py: held-out recordings {held_out} are not the run's "
                 f"{state['validation_recordings']}")
    torch_net, seconds = train(config, seed, windows, train_idx, norm, a.log_every)
    ours_net, _ = ref.load(ours_dir)
    mse, hold, count = score({"ours": ours_net, "torch": torch_net}, m, windows, val_idx, norm)
    report = {
        "dataset": a.dataset, "prediction": m["prediction"], "weighting": m["weighting"],
        "steps": state["step"], "train_windows": len(train_idx), "held_out_windows": count,
        "ours_sample_mse": mse["ours"], "torch_sample_mse": mse["torch"], "hold_mse": hold,
        "ours_ratio": mse["ours"] / hold, "torch_ratio": mse["torch"] / hold,
        "torch_train_s": seconds, "torch": torch.__version__,
    }
    if a.json:
        print(json.dumps(report))
    else:
        print(f"{m['prediction']:<8} {m['weighting']:<18} ours {report['ours_ratio']:.3f}  "
              f"torch+diffusers {report['torch_ratio']:.3f}  (of the hold, {count} held-out windows)")


if __name__ == "__main__":
    main()

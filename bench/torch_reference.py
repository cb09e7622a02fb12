"""soccerdata's network in PyTorch: loads a model directory's `config.json` and
`model.safetensors` (no renaming: the module tree mirrors ours) and computes what ours
computes. Two uses:

* interop: PyTorch users can take our weights (`load(dir)` gives an `nn.Module`);
* the baseline of `soccerdata bench vs-torch`, which runs this file as a server (`serve`)
  and times both sides alternately on the same inputs.

Protocol of `serve`: one JSON request a line on stdin, one JSON answer a line on stdout.
  {"op": "load", "name": N, "dir": D}        -> {"parameters": P}
  {"op": "check", "name": N, "case": C}      -> writes C/torch_*.bin, answers {}
  {"op": "time", "name": N, "case": C, "row": R, "reps": K} -> {"ms": [...]}
Cases are directories of little-endian f32/i64 arrays (`*.bin`) named in `case.json`.
"""

import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from safetensors.torch import load_file
from torch import nn

JOINTS = 20
GAME_STATES = 4
RESNET_FEATURES = 512


def sinusoidal(positions, dim):
    """Rows of sin on the first half of the features, cos on the second (ours)."""
    half = dim // 2
    i = torch.arange(half, dtype=torch.float64)
    freq = torch.exp(-math.log(10000.0) * i / max(half, 1))
    p = positions.to(torch.float64)[:, None] * freq[None, :]
    out = torch.cat([p.sin(), p.cos()], dim=1)
    if dim > 2 * half:
        out = torch.cat([out, torch.zeros(len(positions), dim - 2 * half, dtype=out.dtype)], 1)
    return out.to(torch.float32)


class Attention(nn.Module):
    """burn's MultiHeadAttention: separate query/key/value/output linears."""

    def __init__(self, d, heads, dropout):
        super().__init__()
        self.query, self.key, self.value, self.output = (nn.Linear(d, d) for _ in range(4))
        self.heads = heads
        self.dropout = dropout

    def split(self, x):
        b, n, d = x.shape
        return x.view(b, n, self.heads, d // self.heads).transpose(1, 2)

    def keys_values(self, memory):
        return self.split(self.key(memory)), self.split(self.value(memory))

    def forward(self, x, memory=None, cached=None):
        """Attention of `x` to `memory` (itself when None), whose keys and values are
        preceded by `cached` ones when given (the latents', kept across a DDIM run)."""
        k, v = self.keys_values(x if memory is None else memory)
        if cached is not None:
            k, v = torch.cat([cached[0], k], 2), torch.cat([cached[1], v], 2)
        q = self.split(self.query(x))
        p = self.dropout if self.training else 0.0
        y = F.scaled_dot_product_attention(q, k, v, dropout_p=p)
        b, h, n, dk = y.shape
        return self.output(y.transpose(1, 2).reshape(b, n, h * dk))


class FeedForward(nn.Module):
    def __init__(self, d, ff, dropout):
        super().__init__()
        self.linear_inner = nn.Linear(d, ff)
        self.linear_outer = nn.Linear(ff, d)
        self.dropout = nn.Dropout(dropout)

    def forward(self, x):
        return self.linear_outer(self.dropout(F.gelu(self.linear_inner(x))))


class EncoderLayer(nn.Module):
    """Pre-norm, burn's names: norm_2 before attention, norm_1 before the feed-forward."""

    def __init__(self, d, ff, heads, dropout):
        super().__init__()
        self.mha = Attention(d, heads, dropout)
        self.norm_1 = nn.LayerNorm(d, eps=1e-5)
        self.norm_2 = nn.LayerNorm(d, eps=1e-5)
        self.pwff = FeedForward(d, ff, dropout)
        self.dropout = nn.Dropout(dropout)

    def forward(self, x):
        x = x + self.dropout(self.mha(self.norm_2(x)))
        return x + self.dropout(self.pwff(self.norm_1(x)))


class DecoderLayer(nn.Module):
    """Pre-norm, burn's names: norm_3 before self-attention, norm_1 before cross-attention,
    norm_2 before the feed-forward."""

    def __init__(self, d, ff, heads, dropout):
        super().__init__()
        self.self_attn = Attention(d, heads, dropout)
        self.cross_attn = Attention(d, heads, dropout)
        self.norm_1, self.norm_2, self.norm_3 = (nn.LayerNorm(d, eps=1e-5) for _ in range(3))
        self.pwff = FeedForward(d, ff, dropout)
        self.dropout = nn.Dropout(dropout)

    def forward(self, x, tail, cached):
        x = x + self.dropout(self.self_attn(self.norm_3(x)))
        x = x + self.dropout(self.cross_attn(self.norm_1(x), tail, cached))
        return x + self.dropout(self.pwff(self.norm_2(x)))


class Stack(nn.Module):
    def __init__(self, layer, n, *args):
        super().__init__()
        self.layers = nn.ModuleList(layer(*args) for _ in range(n))


class PatchEncoder(nn.Module):
    def __init__(self, m, dims, layers):
        super().__init__()
        self.patch = m["patch"]
        h = m["hidden"]
        self.embed = nn.Linear(self.patch * dims, h)
        self.encoder = Stack(EncoderLayer, layers, h, h * m["ff_mult"], m["heads"], m["dropout"])

    def forward(self, x):
        b, t, d = x.shape
        x = self.embed(x.reshape(b, t // self.patch, self.patch * d))
        x = x + sinusoidal(torch.arange(x.shape[1]), x.shape[2])[None]
        for layer in self.encoder.layers:
            x = layer(x)
        return x


class Downsample(nn.Module):
    def __init__(self, cin, cout, stride):
        super().__init__()
        self.conv = nn.Conv2d(cin, cout, 1, stride, bias=False)
        self.bn = nn.BatchNorm2d(cout, eps=1e-5)


class BasicBlock(nn.Module):
    def __init__(self, cin, cout, stride):
        super().__init__()
        self.conv1 = nn.Conv2d(cin, cout, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(cout, eps=1e-5)
        self.conv2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(cout, eps=1e-5)
        self.downsample = Downsample(cin, cout, stride) if stride != 1 or cin != cout else None

    def forward(self, x):
        identity = x if self.downsample is None else self.downsample.bn(self.downsample.conv(x))
        y = F.relu(self.bn1(self.conv1(x)))
        return F.relu(self.bn2(self.conv2(y)) + identity)


class ResNet18(nn.Module):
    def __init__(self):
        super().__init__()
        self.conv1 = nn.Conv2d(3, 64, 7, 2, 3, bias=False)
        self.bn1 = nn.BatchNorm2d(64, eps=1e-5)
        stage = lambda cin, cout, s: nn.ModuleList([BasicBlock(cin, cout, s), BasicBlock(cout, cout, 1)])
        self.layer1, self.layer2 = stage(64, 64, 1), stage(64, 128, 2)
        self.layer3, self.layer4 = stage(128, 256, 2), stage(256, 512, 2)

    def feature_map(self, x):
        x = F.max_pool2d(F.relu(self.bn1(self.conv1(x))), 3, 2, 1)
        for block in (*self.layer1, *self.layer2, *self.layer3, *self.layer4):
            x = block(x)
        return x


class ImageEncoder(nn.Module):
    def __init__(self, m):
        super().__init__()
        h = m["hidden"]
        self.backbone = ResNet18()
        c = m.get("frame_channels")
        self.squeeze = nn.Conv2d(RESNET_FEATURES, c, 1) if c else None
        side = -(-m["image_size"] // 32)
        self.proj = nn.Linear(c * side * side if c else RESNET_FEATURES, h)
        heads = m.get("image_heads") or m["heads"]
        self.temporal = Stack(EncoderLayer, m["image_layers"], h, h * m["ff_mult"], heads, m["dropout"])

    def frame_features(self, pixels):
        x = self.backbone.feature_map(pixels)
        if self.squeeze is None:
            return x.mean(dim=(2, 3))
        return self.squeeze(x).flatten(1)

    def tokens(self, features):
        x = self.proj(features)
        x = x + sinusoidal(torch.arange(x.shape[1]), x.shape[2])[None]
        for layer in self.temporal.layers:
            x = layer(x)
        return x


class SoccerDiffusion(nn.Module):
    def __init__(self, m):
        super().__init__()
        h = m["hidden"]
        self.hidden = h
        rot = {"Quaternion": 4, "AxisAngle": 3, "RollPitch": 2, "FiveD": 5}[m["orientation"]]
        self.joints = PatchEncoder(m, JOINTS, m["joint_layers"]) if m["use_joints"] else None
        self.commands = PatchEncoder(m, JOINTS, m["command_layers"]) if m["use_commands"] else None
        self.rotation = PatchEncoder(m, rot, m["rotation_layers"]) if m["use_rotation"] else None
        self.images = ImageEncoder(m) if m["use_images"] else None
        self.game_state = nn.Embedding(GAME_STATES, h) if m["use_game_state"] else None
        self.step = nn.Linear(h, h)
        self.traj_in = nn.Linear(JOINTS, h)
        self.decoder = Stack(DecoderLayer, m["decoder_layers"], h, h * m["ff_mult"], m["heads"], m["dropout"])
        self.traj_out = nn.Linear(h, JOINTS)

    def encode(self, joint_state, commands, rotation, game_state, pixels=None, index=None, features=None):
        parts = []
        for enc, x in ((self.joints, joint_state), (self.commands, commands), (self.rotation, rotation)):
            if enc is not None:
                parts.append(enc(x))
        if self.images is not None and (pixels is not None or features is not None):
            b = joint_state.shape[0]
            if features is None:
                features = self.images.frame_features(pixels)[index].reshape(b, len(index) // b, -1)
            parts.append(self.images.tokens(features))
        if self.game_state is not None:
            parts.append(self.game_state(game_state)[:, None])
        return torch.cat(parts, 1) if parts else None

    def memory(self, latents):
        """Each decoder layer's cross-attention keys and values of the latents."""
        if latents is None:
            return [None] * len(self.decoder.layers)
        return [layer.cross_attn.keys_values(latents) for layer in self.decoder.layers]

    def decode(self, latents, x_t, t):
        return self.decode_with(self.memory(latents), x_t, t)

    def decode_with(self, memory, x_t, t):
        """The memory is the latents (keys and values in `memory`) and the step token."""
        f = x_t.shape[1]
        step = self.step(sinusoidal(t, self.hidden))[:, None]
        y = self.traj_in(x_t) + sinusoidal(torch.arange(f), self.hidden)[None] + step
        for layer, cached in zip(self.decoder.layers, memory):
            y = layer(y, step, cached)
        return self.traj_out(y)


def load(directory):
    """The model in `directory` (config.json + model.safetensors), in eval mode."""
    d = Path(directory)
    config = json.loads((d / "config.json").read_text())
    net = SoccerDiffusion(config["model"])
    state = load_file(str(d / "model.safetensors"))
    net.load_state_dict(state, strict=True)
    return net.eval(), config


def alphas_cumprod(steps):
    """The squared-cosine schedule (Nichol & Dhariwal), betas capped at 0.999, as ours."""
    f = lambda t: math.cos((t / steps + 0.008) / 1.008 * math.pi / 2) ** 2
    out, ab = [], 1.0
    for t in range(steps):
        ab *= 1.0 - min(1.0 - f(t + 1) / f(t), 0.999)
        out.append(ab)
    return out


def ddim(net, config, latents, x, steps):
    """Deterministic DDIM, leading spacing, x0 clipped as the model's `clip_sample`; the
    latents' keys and values computed once for all steps, as ours."""
    m = config["model"]
    ab = alphas_cumprod(m["diffusion_steps"])
    stride = m["diffusion_steps"] // steps
    ts = [k * stride for k in reversed(range(steps))]
    clip = m["clip_sample"]
    b = x.shape[0]
    memory = net.memory(latents)
    for k, t in enumerate(ts):
        out = net.decode_with(memory, x, torch.full((b,), t))
        a, a_prev = ab[t], (ab[ts[k + 1]] if k + 1 < len(ts) else 1.0)
        if m["prediction"] == "epsilon":
            eps = out
        else:
            eps = (x - math.sqrt(a) * out) / max(math.sqrt(1 - a), 1e-6)
        x0 = (x - math.sqrt(1 - a) * eps) / math.sqrt(a)
        if clip > 0:
            # Clip x0 and take the noise consistent with it (as diffusers and ours).
            x0 = x0.clamp(-clip, clip)
            eps = (x - math.sqrt(a) * x0) / math.sqrt(1 - a)
        x = math.sqrt(a_prev) * x0 + math.sqrt(1 - a_prev) * eps
    return x


def read_case(case):
    c = Path(case)
    manifest = json.loads((c / "case.json").read_text())
    arrays = {}
    for name, (dtype, shape) in manifest["arrays"].items():
        a = np.fromfile(c / f"{name}.bin", dtype=np.dtype(dtype).newbyteorder("<")).reshape(shape)
        arrays[name] = torch.from_numpy(a.astype(a.dtype.newbyteorder("=")))
    return manifest, arrays


def encoder_inputs(a):
    keys = ("joint_state", "commands", "rotation", "game_state", "pixels", "index", "features")
    return {k: a[k] for k in keys if k in a}


def write(case, name, tensor):
    tensor.detach().numpy().astype("<f4").tofile(Path(case) / f"torch_{name}.bin")


class Server:
    def __init__(self):
        self.models = {}

    def load(self, name, dir):
        net, config = load(dir)
        self.models[name] = (net, config)
        return {"parameters": sum(p.numel() for p in net.parameters())}

    def check(self, name, case):
        net, config = self.models[name]
        _, a = read_case(case)
        with torch.inference_mode():
            latents = net.encode(**encoder_inputs(a))
            out = net.decode(latents, a["x_t"], a["t"])
            if latents is not None:
                write(case, "latents", latents)
            write(case, "output", out)
            write(case, "ddim", ddim(net, config, latents, a["x_t"], config["model"]["sample_steps"]))
            if net.images is not None and "pixels" in a:
                write(case, "frame_features", net.images.frame_features(a["pixels"]))
        return {}

    def time(self, name, case, row, reps):
        net, config = self.models[name]
        manifest, a = read_case(case)
        ms = []
        if row == "train":
            return {"ms": self.train(net, config, a, reps)}
        with torch.inference_mode():
            inputs = encoder_inputs(a)
            latents = net.encode(**inputs)
            for _ in range(reps + 1):  # the first call warms up
                began = time.perf_counter()
                if row == "decoder":
                    net.decode(latents, a["x_t"], a["t"])
                elif row == "ddim":
                    ddim(net, config, latents, a["x_t"], config["model"]["sample_steps"])
                elif row == "frame":
                    net.images.frame_features(a["pixels"][:1])
                elif row == "student":
                    net.decode(net.encode(**inputs), a["x_t"], a["t"])
                else:
                    raise ValueError(f"unknown row {row!r}")
                ms.append((time.perf_counter() - began) * 1e3)
        return {"ms": ms[1:]}

    def train(self, net, config, a, reps):
        """Training steps: forward with dropout, the plain MSE on the noise, backward, AdamW."""
        if not hasattr(net, "optimizer"):
            net.optimizer = torch.optim.AdamW(net.parameters(), lr=1e-4)
        net.train()
        inputs = encoder_inputs(a)
        ms = []
        for _ in range(reps + 1):
            began = time.perf_counter()
            out = net.decode(net.encode(**inputs), a["x_t"], a["t"])
            loss = F.mse_loss(out, a["noise"])
            net.optimizer.zero_grad(set_to_none=True)
            loss.backward()
            net.optimizer.step()
            ms.append((time.perf_counter() - began) * 1e3)
        net.eval()
        return ms[1:]


def serve():
    threads = int(os.environ.get("SOCCERDATA_TORCH_THREADS", "2"))
    torch.set_num_threads(threads)
    torch.manual_seed(0)
    server = Server()
    for line in sys.stdin:
        request = json.loads(line)
        op = request.pop("op")
        try:
            answer = getattr(server, op)(**request)
        except Exception as e:  # the driver prints it with the request
            answer = {"error": f"{type(e).__name__}: {e}"}
        answer["torch"] = torch.__version__
        print(json.dumps(answer), flush=True)


if __name__ == "__main__":
    if sys.argv[1:] == ["serve"]:
        serve()
    else:
        sys.exit("usage: torch_reference.py serve")

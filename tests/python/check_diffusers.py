"""Our diffusion against Hugging Face diffusers' own schedulers (tests/diffusers.rs).

Reads the case file our side wrote (the starting noise, a clean sample and training noise,
our schedule, our add_noise and our DDIM results) and computes the same with
`DDPMScheduler(beta_schedule="squaredcos_cap_v2")` and `DDIMScheduler` (leading spacing,
alpha 1 at the end), the decoder being the same fixed function on both sides:
`out = tanh(0.7 x + 0.3 t / 1000)`. Prints the largest differences as JSON, and exits 1
when one is beyond f32 rounding (diffusers' default DDIM, which keeps the network's noise
where the clip of x0 bites, is printed and not held to it).

    python check_diffusers.py CASES.json
"""

import json
import sys

import torch
from diffusers import DDIMScheduler, DDPMScheduler


def decoder(x, t):
    return torch.tanh(0.7 * x + 0.3 * t / 1000.0)


def main():
    cases = json.load(open(sys.argv[1]))
    shape = cases["shape"]
    ddpm = DDPMScheduler(num_train_timesteps=1000, beta_schedule="squaredcos_cap_v2")
    ours_ab = torch.tensor(cases["alphas_cumprod"], dtype=torch.float64)
    out = {"alphas_cumprod": (ddpm.alphas_cumprod.double() - ours_ab).abs().max().item()}

    x0 = torch.tensor(cases["x0"], dtype=torch.float32).reshape(shape)
    eps = torch.tensor(cases["eps"], dtype=torch.float32).reshape(shape)
    t = torch.tensor(cases["t"], dtype=torch.long)
    noisy = ddpm.add_noise(x0, eps, t)
    out["add_noise"] = (noisy - torch.tensor(cases["add_noise"]).reshape(shape)).abs().max().item()

    out["ddim"] = []
    for case in cases["ddim"]:
        clip = case["clip"]
        sched = DDIMScheduler(
            num_train_timesteps=1000,
            beta_schedule="squaredcos_cap_v2",
            prediction_type=case["prediction"],
            clip_sample=clip is not None,
            clip_sample_range=clip if clip is not None else 1.0,
            set_alpha_to_one=True,
            steps_offset=0,
            timestep_spacing="leading",
        )
        sched.set_timesteps(cases["steps"])
        ours = torch.tensor(case["ours"]).reshape(shape)
        diffs = {}
        # Ours takes the noise consistent with the clipped x0 (diffusers'
        # use_clipped_model_output); diffusers' default keeps the model's.
        for clipped in (True, False):
            x = torch.tensor(cases["noise"], dtype=torch.float32).reshape(shape)
            for step in sched.timesteps:
                x = sched.step(decoder(x, float(step)), step, x, eta=0.0,
                               use_clipped_model_output=clipped).prev_sample
            diffs["clipped_output" if clipped else "default"] = (x - ours).abs().max().item()
        out["ddim"].append({
            "prediction": case["prediction"],
            "clip": clip,
            "timesteps": [int(s) for s in sched.timesteps] == case["timesteps"],
            **diffs,
        })
    print(json.dumps(out))
    bad = out["alphas_cumprod"] > 1e-6 or out["add_noise"] > 1e-5 or any(
        not c["timesteps"] or c["clipped_output"] > 1e-4 for c in out["ddim"])
    sys.exit(1 if bad else 0)


if __name__ == "__main__":
    main()

"""Training-step throughput of the pix2pix GAN on this machine; prints JSON.

Measures full pix2pix steps (G forward, D step on the detached fake, G step: the loop body
of ``RestorerModule.training_step`` with a discriminator) on random 256x256 batches, for the pix2pix network
(unet_256 + 70x70 PatchGAN) and, as a baseline in the same run, the tiny smoke network.
Usage: python scripts/bench_train.py [--steps 3] [--batch 1] [--threads N]
"""

from __future__ import annotations

import argparse
import json
import time

import torch
import torch.nn.functional as F

from ruig.lit.module import RestorerModule


def pix2pix(num_downs: int = 8, ngf: int = 64, ndf: int = 64, n_layers: int = 3) -> RestorerModule:
    """A pix2pix GAN as conf/model/pix2pix.yaml gives it, with the sizes given."""
    return RestorerModule(net={"_target_": "ruig.nn.UNetGenerator", "num_downs": num_downs, "ngf": ngf},
                          discriminator={"_target_": "ruig.nn.PatchDiscriminator", "ndf": ndf, "n_layers": n_layers},
                          losses={"gan": 1.0, "l1": 100.0})


def steps_per_second(model: RestorerModule, batch: int, size: int, steps: int) -> float:
    opt_g, opt_d = (torch.optim.Adam(m.parameters(), lr=2e-4, betas=(0.5, 0.999))
                    for m in (model.net, model.discriminator))
    x, y = torch.rand(batch, 3, size, size), torch.rand(batch, 3, size, size)

    def step():
        fake = model(x)
        real_logits, fake_logits = model.discriminator(x, y), model.discriminator(x, fake.detach())
        loss_d = 0.5 * (F.binary_cross_entropy_with_logits(real_logits, torch.ones_like(real_logits))
                        + F.binary_cross_entropy_with_logits(fake_logits, torch.zeros_like(fake_logits)))
        opt_d.zero_grad()
        loss_d.backward()
        opt_d.step()
        logits = model.discriminator(x, fake)
        loss_g = F.binary_cross_entropy_with_logits(logits, torch.ones_like(logits)) + 100 * F.l1_loss(fake, y)
        opt_g.zero_grad()
        loss_g.backward()
        opt_g.step()

    step()
    start = time.perf_counter()
    for _ in range(steps):
        step()
    return steps / (time.perf_counter() - start)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=3)
    ap.add_argument("--batch", type=int, default=1)
    ap.add_argument("--threads", type=int, default=torch.get_num_threads())
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    full = steps_per_second(pix2pix().train(), args.batch, 256, args.steps)
    tiny = steps_per_second(pix2pix(num_downs=6, ngf=8, ndf=8, n_layers=2).train(), args.batch, 256, args.steps)
    print(json.dumps({
        "threads": args.threads, "batch": args.batch, "size": 256,
        "pix2pix_unet256_steps_per_s": round(full, 3), "pix2pix_images_per_s": round(full * args.batch, 3),
        "tiny_baseline_images_per_s": round(tiny * args.batch, 3), "pix2pix_over_tiny": round(full / tiny, 4),
    }, indent=1))


if __name__ == "__main__":
    main()

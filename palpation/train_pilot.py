"""Train the learned pilot (:mod:`palpation.learned_pilot`) on the noise bench's tuning skin.

Run as ``python -m palpation.train_pilot --out DIR [--steps N] [--seed S]``; writes
``DIR/pilot_net.pt`` (the weights of the best validation step), ``DIR/model_card.md`` /
``.json`` (data, steps, losses, validation numbers, training time) and ``DIR/log.json``.
Deterministic from ``--seed`` on one torch thread (``--threads``).

Data: **only the tuning surface** of ``palpate bench-noise`` and ``bench_force_bound``
(:func:`palpation.noise_bench.generated_surface`: skin seed 3 of the default skin model, a 12 mm
patch) at grid spacings :data:`TRAIN_SPACINGS_UM` (30-100 µm); the held-out variant
(:data:`palpation.noise_bench.HELD_OUT_SKIN`, seed 11) and the regression tests' surfaces (skin
seed 5) are never generated here.  The last :data:`VALIDATION_FRACTION` of each map's rows is
kept for validation (tuning data too: it measures fit, not generalisation, which the benches'
held-out set does).  Each training sample: the clean map scaled by a random relief gain
(0.6-1.6), error of the bench's two kinds (white, or white through a Gaussian of 0-3 cells,
rescaled to its rms level, as :func:`palpation.noise_bench.add_noise`) at a level of 1-50 µm,
uniform or modulated by a random mask (half the map clean, or a smooth field: the per-cell
``z_std_m`` case), a claimed sigma off the true one by up to 25 % (the blind estimate's error),
and now and then a clean map that claims a little noise (a blind estimate on clean skin).  Each
noisy map comes with its threshold pilot (the network refines it, :mod:`palpation.pilot_net`), so
:data:`BANK_PER_SPACING` of them per grid are made once and each step takes crops of 64 cells
from them, with the 8 flips / transposes.  Loss (gradient norm clipped to 1): mean square of the pilot's error and of its two
finite differences (the lateral force follows slopes), in units of the noise level.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np
from scipy import ndimage

__all__ = ["main", "train", "TRAIN_SPACINGS_UM", "VALIDATION_FRACTION"]

#: Grid spacings of the training maps, µm.
TRAIN_SPACINGS_UM = (30.0, 35.0, 40.0, 50.0, 60.0, 70.0, 80.0, 90.0, 100.0)
#: Fraction of each map's rows (the last ones) kept for validation.
VALIDATION_FRACTION = 0.2
CROP_CELLS = 64
#: Largest gradient norm of a step.
GRAD_CLIP = 1.0
MAPS_PER_STEP = 4
CROPS_PER_MAP = 4
#: Noisy versions of each training map, made once (each with its threshold pilot).
BANK_PER_SPACING = 12
LEVELS_M = (1e-6, 50e-6)
CORRELATION_CELLS = (0.0, 3.0)
#: Validation cases: (spacing µm, kind, level µm, correlation cells).
VALIDATION_CASES = tuple((sp, kind, level, corr) for sp in (30.0, 80.0, 100.0)
                         for kind, level, corr in (("correlated", 25.0, 1.5), ("white", 10.0, 0.0)))


def _noise_field(rng: np.random.Generator, shape, correlation_cells: float) -> np.ndarray:
    """Unit-rms error of the bench's kind: white, or white through a Gaussian (wrapping)."""
    n = rng.standard_normal(shape)
    if correlation_cells > 0:
        n = ndimage.gaussian_filter(n, correlation_cells, mode="wrap")
    return n / max(float(n.std()), 1e-30)


def _mask(rng: np.random.Generator, shape) -> np.ndarray:
    """Where the error is (0-1): uniform, a half-plane, or a smooth random field."""
    kind = rng.random()
    if kind < 0.75:
        return np.ones(shape)
    if kind < 0.875:
        y, x = np.mgrid[0:shape[0], 0:shape[1]]
        angle = rng.uniform(0, 2 * math.pi)
        d = (x - shape[1] * rng.uniform(0.3, 0.7)) * math.cos(angle) + (y - shape[0] * rng.uniform(0.3, 0.7)) * math.sin(angle)
        return (d > 0).astype(float)
    from depth.synthetic.skin_model import smooth_noise

    field = smooth_noise(rng, shape, rng.uniform(8, 32))
    field = (field - field.min()) / max(float(np.ptp(field)), 1e-12)
    return field


def _sample_map(rng: np.random.Generator, clean: np.ndarray, spacing_m: float):
    """One noisy version of ``clean`` (a grid of ``spacing_m``): the network's inputs (the
    threshold pilot's with the sample's correlation length included), the true error and the
    claimed sigma, both over ``sigma_ref``."""
    from palpation.learned_pilot import network_inputs
    from palpation.local_wiener import patch_cells

    gain = math.exp(rng.uniform(math.log(0.6), math.log(1.6)))
    z0 = clean * gain
    corr = 0.0 if rng.random() < 0.25 else rng.uniform(*CORRELATION_CELLS)
    if rng.random() < 0.1:  # clean skin, a small claimed noise (a blind estimate's false alarm)
        error = np.zeros_like(z0)
        sigma = np.full(z0.shape, math.exp(rng.uniform(math.log(0.5e-6), math.log(5e-6))))
    else:
        level = math.exp(rng.uniform(*np.log(LEVELS_M)))
        mask = _mask(rng, z0.shape)
        error = level * mask * _noise_field(rng, z0.shape, corr)
        claim = math.exp(rng.uniform(math.log(0.8), math.log(1.25))) if rng.random() < 0.5 else 1.0
        sigma = level * claim * mask
    x, ref = network_inputs(z0 + error, sigma, corr, patch_cells(spacing_m))
    return x, (error / ref).astype(np.float32), (sigma / ref).astype(np.float32)


def _crops(rng: np.random.Generator, arrays, rows: int, n: int):
    """``n`` random crops (same place, same flip) of ``arrays`` from the first ``rows`` rows."""
    out = []
    height, width = arrays[0].shape[-2:]
    for _ in range(n):
        r = int(rng.integers(0, rows - CROP_CELLS + 1))
        c = int(rng.integers(0, width - CROP_CELLS + 1))
        k, flip = int(rng.integers(0, 4)), bool(rng.integers(0, 2))
        crop = []
        for a in arrays:
            p = a[..., r:r + CROP_CELLS, c:c + CROP_CELLS]
            p = np.rot90(p, k, axes=(-2, -1))
            crop.append(np.ascontiguousarray(p[..., ::-1] if flip else p))
        out.append(crop)
    return out


def _loss(torch, net, x, error, sigma):
    """Mean square of the pilot's error and of its finite differences (units of sigma_ref)."""
    residual = error - sigma * (x[:, 2:3] + net(x))  # (z - pilot) - (z - clean), over sigma_ref
    return (residual ** 2).mean() + (torch.diff(residual, dim=-1) ** 2).mean() + (torch.diff(residual, dim=-2) ** 2).mean()


def _validate(maps: dict, seed: int, fixed: dict, cases=VALIDATION_CASES) -> list[dict]:
    """Per validation case: rms error of the learned and the threshold pilots and of the final
    filter with each, over the validation rows (µm), on a fixed noise draw; ``fixed`` caches the
    threshold pilot's figures (they do not change with the network)."""
    from palpation.learned_pilot import learned_pilot
    from palpation.local_wiener import denoise_local, patch_cells, threshold_pilot

    rows = []
    for k, (sp, kind, level, corr) in enumerate(cases):
        clean = maps[sp]
        rng = np.random.default_rng([seed, 7, k])
        noisy = clean + level * 1e-6 * _noise_field(rng, clean.shape, corr)
        start = int(round(clean.shape[0] * (1 - VALIDATION_FRACTION)))
        n = patch_cells(sp * 1e-6)

        def rms(m):
            return float(np.sqrt(np.mean((m - clean)[start:] ** 2)) * 1e6)

        if k not in fixed:
            fixed[k] = {"noisy_rms_um": rms(noisy),
                        "threshold_pilot_rms_um": rms(threshold_pilot(noisy, level * 1e-6, corr, n)),
                        "filter_threshold_rms_um": rms(denoise_local(noisy, level * 1e-6, corr, n))}
        learned = learned_pilot(noisy, level * 1e-6, corr, n, weights=maps["_weights"])
        rows.append({"spacing_um": sp, "noise": kind, "level_um": level, "correlation_cells": corr, **fixed[k],
                     "learned_pilot_rms_um": rms(learned),
                     "filter_learned_rms_um": rms(denoise_local(noisy, level * 1e-6, corr, n, pilot=learned))})
    return rows


def train(out: Path, steps: int, seed: int, lr: float, val_every: int, threads: int, widths=None,
          spacings_um=TRAIN_SPACINGS_UM, validation_cases=VALIDATION_CASES) -> dict:
    """Train, keep the best validation step's weights in ``out``; returns the model card's data.

    ``spacings_um`` and ``validation_cases`` (each case's grid among ``spacings_um``): the
    training grids and validation cases (defaults :data:`TRAIN_SPACINGS_UM`, :data:`VALIDATION_CASES`;
    smaller ones for tests)."""
    import torch
    from tqdm import tqdm

    from palpation.noise_bench import generated_surface
    from palpation.pilot_net import DEFAULT_WIDTHS, PilotNet, save_pilot

    torch.set_num_threads(threads)
    torch.manual_seed(seed)
    torch.use_deterministic_algorithms(True)
    rng = np.random.default_rng(seed)
    started = time.perf_counter()
    maps = {sp: generated_surface(sp * 1e-6).z.astype(np.float64) for sp in spacings_um}
    spacings = list(spacings_um)
    widths = tuple(widths or DEFAULT_WIDTHS)
    net = PilotNet(widths)
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    warm = max(1, steps // 20)  # linear warm-up over 5 % of the steps, then a cosine to 0
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda k: min(1.0, (k + 1) / warm) * 0.5 * (1.0 + math.cos(math.pi * min(k, steps) / steps)))
    out.mkdir(parents=True, exist_ok=True)
    weights = out / "pilot_net.pt"
    tmp_weights = out / "pilot_net.last.pt"
    log, best, window, fixed = [], None, [], {}
    # the threshold pilot of a 400-cell map takes about a second: a bank of noisy maps, made once
    bank = [(_sample_map(rng, maps[sp], sp * 1e-6), int(round(maps[sp].shape[0] * (1 - VALIDATION_FRACTION))))
            for sp in tqdm(spacings, desc="noisy maps") for _ in range(BANK_PER_SPACING)]
    bar = tqdm(range(1, steps + 1), desc="train pilot")
    for step in bar:
        batch = []
        for _ in range(MAPS_PER_STEP):
            sample, rows = bank[int(rng.integers(0, len(bank)))]
            batch += _crops(rng, sample, rows, CROPS_PER_MAP)
        x = torch.from_numpy(np.stack([b[0] for b in batch]))
        error = torch.from_numpy(np.stack([b[1] for b in batch]))[:, None]
        sigma = torch.from_numpy(np.stack([b[2] for b in batch]))[:, None]
        net.train()
        loss = _loss(torch, net, x, error, sigma)
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(net.parameters(), GRAD_CLIP)  # clean maps claiming little noise: large inputs
        opt.step()
        sched.step()
        window.append(float(loss.detach()))
        bar.set_postfix(loss=f"{np.mean(window[-50:]):.4f}")
        if step % val_every == 0 or step == steps:
            net.eval()
            save_pilot(net, tmp_weights, {"step": step})
            val = _validate({**maps, "_weights": tmp_weights}, seed, fixed, validation_cases)
            score = float(np.mean([v["filter_learned_rms_um"] / v["filter_threshold_rms_um"] for v in val]))
            entry = {"step": step, "time_s": time.perf_counter() - started, "train_loss": float(np.mean(window)),
                     "val_filter_rms_ratio": score, "validation": val}
            window = []
            log.append(entry)
            tqdm.write(f"step {step}: train loss {entry['train_loss']:.4f}, val filter rms learned/threshold {score:.3f}")
            if best is None or score < best["val_filter_rms_ratio"]:
                best = entry
                save_pilot(net, weights, {"step": step, "seed": seed, "val_filter_rms_ratio": score})
    tmp_weights.unlink(missing_ok=True)
    return {"steps": steps, "seed": seed, "lr": lr, "threads": threads, "widths": list(widths),
            "parameters": int(sum(p.numel() for p in net.parameters())), "time_s": time.perf_counter() - started,
            "torch": torch.__version__, "best": best, "log": log}


def _model_card(card: dict, command: str) -> str:
    from depth.report import markdown_table

    best = card["best"]
    cols = ["spacing_um", "noise", "level_um", "correlation_cells", "noisy_rms_um", "threshold_pilot_rms_um",
            "learned_pilot_rms_um", "filter_threshold_rms_um", "filter_learned_rms_um"]
    return "\n".join([
        "# Model card: learned pilot of the local Wiener filter (palpation.pilot_net)", "",
        f"- Trained by: `{command}` ({card['time_s']:.0f} s wall on {card['threads']} torch thread(s) of a shared "
        f"2-core machine, torch {card['torch']}).",
        f"- Model: residual U-Net of {len(card['widths'])} levels, widths {card['widths']}, {card['parameters']} parameters; inputs "
        "(z high-pass / sigma_ref, sigma / sigma_ref, (z - threshold pilot) / sigma_ref), output a correction of "
        "the threshold pilot's error in each cell's sigma (soft clip 4).",
        f"- Data: the noise bench's tuning surface only (generated_surface: skin seed 3, default skin model, 12 mm) at "
        f"{', '.join(f'{s:g}' for s in TRAIN_SPACINGS_UM)} µm; rows above the last {VALIDATION_FRACTION:.0%} for "
        "training, those for validation. White and Gaussian-correlated error (0-3 cells) at 1-50 µm, uniform or "
        "masked, claims off by up to 25 %, 10 % clean maps that claim 0.5-5 µm; relief gain 0.6-1.6; "
        f"{BANK_PER_SPACING} noisy maps per grid (each with its threshold pilot), made once; "
        f"{MAPS_PER_STEP * CROPS_PER_MAP} crops of {CROP_CELLS} cells per step. Held-out surfaces: never generated.",
        f"- Steps: {card['steps']} (Adam, learning rate {card['lr']:g}: 5 % linear warm-up, then a cosine to 0), seed {card['seed']}; the weights "
        f"shipped are those of step {best['step']}, the best validation score (mean over the cases of the final "
        f"filter's rms error with this pilot over that with the threshold pilot: {best['val_filter_rms_ratio']:.3f}).",
        f"- Loss (gradient norm clipped to {GRAD_CLIP:g}): mean square of the pilot's error and of its x / y finite differences, in units of the noise "
        f"level; mean over the last validation window at the shipped step: {best['train_loss']:.4f}.", "",
        "## Validation at the shipped step (tuning surface, validation rows, one fixed noise draw)", "",
        markdown_table(cols, [[v[k] for k in cols] for v in best["validation"]]), "",
        "## Training log", "",
        markdown_table(["step", "time_s", "train_loss", "val_filter_rms_ratio"],
                       [[e["step"], e["time_s"], e["train_loss"], e["val_filter_rms_ratio"]] for e in card["log"]]),
        "", "Validation rows are tuning data (the same surface as training, other rows): a measure of fit. "
        "Generalisation is measured by the benches on the held-out skin variant "
        "(`assets/docs/reports/force_learned_pilot/`)."])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m palpation.train_pilot", description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder (weights, model card, log)")
    parser.add_argument("--steps", type=int, default=3000, help="training steps (default 3000)")
    parser.add_argument("--seed", type=int, default=0, help="seed of everything random (default 0)")
    parser.add_argument("--lr", type=float, default=1e-3, help="peak learning rate (default 1e-3)")
    parser.add_argument("--val-every", type=int, default=500, help="steps between validations (default 500)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    args = parser.parse_args(argv)
    from depth.fileio import atomic_write
    from depth.report import command_line
    from palpation.params import positive

    try:
        positive("--steps", args.steps, "steps")
        positive("--val-every", args.val_every, "steps")
        positive("--threads", args.threads, "threads")
        positive("--lr", args.lr, "")
    except ValueError as exc:
        parser.error(str(exc))
    out = Path(args.out)
    card = train(out, args.steps, args.seed, args.lr, args.val_every, args.threads)
    command = command_line("python -m palpation.train_pilot", argv)
    with atomic_write(out / "model_card.md", "w") as fh:
        fh.write(_model_card(card, command) + "\n")
    with atomic_write(out / "model_card.json", "w") as fh:
        json.dump({k: v for k, v in card.items() if k != "log"} | {"command": command}, fh, indent=1)
    with atomic_write(out / "log.json", "w") as fh:
        json.dump(card["log"], fh, indent=1)
    print(f"wrote {out}/pilot_net.pt, model_card.md/.json, log.json")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

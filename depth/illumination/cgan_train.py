"""Training of the pix2pix generator of :mod:`depth.illumination.cgan` (Sec. 3.1 and 4.1 of Ko et al. 2018).

``train_cgan(config)``:

* data: synthetic pairs of :mod:`depth.synthetic.skin_images` (train seeds for training, val seeds for
  validation; the test seeds only for the model card's final numbers), or real pairs from a
  folder (``input/`` + ``reference/``, see :func:`depth.synthetic.skin_images.load_pair_folder`), split
  90/10 into training and validation by name;
* learning rate: constant, then (pix2pix's "linear" policy) decaying linearly to zero over the
  last ``1 - decay_from`` of the steps;
* every step: a batch of random crops (real pairs: with random flips / 90-degree rotations); D on
  (input, target) vs (input, G(input)) with BCE-with-logits, then G with
  ``gan_weight`` * GAN + ``l1_weight`` * L1 + ``eq_weight`` * equivariance + ``warp_weight`` * warp:

  - *equivariance* (issue 11): ``|G(S_delta x) - S_delta G(x)|`` for a random sub-pixel Fourier
    shift ``delta`` per crop (uniform in +-``max_shift_px`` in each axis; the shift of a crop is
    taken on its reflect-padded extension, so it rings little at the border), over the interior;
  - *warp consistency* (synthetic pairs): the crop's neighbour view (the same scene with a
    parallax of a known disparity, :func:`depth.synthetic.skin_images.make_pair` ``with_neighbour``)
    through G must equal G of the crop warped by the true flow: ``|G(x_n) - W_flow(G(x))|``;

  synthetic training pairs come from the domain-randomised renderer (``variant="train"``);
* every ``val_every`` steps: SSIM / PSNR / MSE and the exposure-invariant scores (fitted PSNR,
  detail SSIM) of G (eval mode) on the validation pairs, and the band shift transfer
  (:mod:`depth.illumination.shift_transfer`) on four of them; the best generator (highest
  validation fitted PSNR) is kept; training stops early after ``patience``
  validations without improvement;
* every ``checkpoint_every`` steps (and on interruption): a checkpoint of G, D, both
  optimisers, the step, the data generator's state and the history, written atomically;
  ``resume=True`` continues from it bit for bit;
* at the end: ``generator.pt`` (the best generator, float16 state_dict + config) and
  ``model_card.json`` / ``model_card.md`` beside it, with test scores on the training renderer's
  test seeds and on the held-out renderer variant (``variant="heldout"``).
"""

from __future__ import annotations

import io
import json
import os
import signal
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch
from torch import nn

from depth.illumination.cgan import (DiscriminatorConfig, GeneratorConfig, PatchDiscriminator, UNetGenerator, init_weights,
                        run_generator, save_generator)
from depth.fileio import MAX_WEIGHTS_BYTES, atomic_save_bytes, atomic_write, check_zip_sizes
from depth.illumination.image_metrics import batch_metrics
from depth.synthetic.skin_images import (describe_generator, load_pair_folder, make_pairs, split_seeds, stack_neighbours,
                                         stack_pairs)

__all__ = ["TrainConfig", "TrainResult", "train_cgan", "load_dataset", "small_config", "write_model_card", "export_checkpoint",
           "torch_fourier_shift", "warp_by_flow", "equivariance_loss", "warp_loss"]


@dataclass
class TrainConfig:
    """Settings of :func:`train_cgan` (reference pix2pix values where they exist)."""

    out_dir: str = "runs/cgan"
    steps: int = 4000
    batch_size: int = 8
    crop: int = 64
    n_train: int = 1500
    n_val: int = 32
    n_test: int = 32
    eval_size: int = 96  # size of the validation and test images (px)
    pairs_folder: str | None = None  # real pairs instead of synthetic ones
    lr: float = 2e-4
    beta1: float = 0.5
    beta2: float = 0.999
    l1_weight: float = 100.0
    gan_weight: float = 1.0
    eq_weight: float = 100.0  # equivariance loss (issue 11)
    warp_weight: float = 50.0  # warp-consistency loss on view pairs (issue 11)
    max_shift_px: float = 0.75  # random sub-pixel shifts of the equivariance loss, per axis
    decay_from: float = 0.5  # fraction of ``steps`` after which lr decays linearly to 0 (pix2pix "linear")
    val_every: int = 200
    checkpoint_every: int = 200
    patience: int = 8
    min_delta_db: float = 0.02
    seed: int = 0
    threads: int = 1  # measured: 1 thread is ~6x faster than 2 on a shared, loaded 2-core machine
    transfer_every_val: bool = True  # band shift transfer at each validation (4 val images)
    resume: bool = False
    progress: bool = True
    generator: GeneratorConfig = field(default_factory=GeneratorConfig)
    discriminator: DiscriminatorConfig = field(default_factory=DiscriminatorConfig)

    def __post_init__(self) -> None:
        for name in ("steps", "batch_size", "crop", "n_train", "n_val", "val_every", "checkpoint_every", "threads",
                     "eval_size"):
            if getattr(self, name) < 1:
                raise ValueError(f"TrainConfig.{name} must be >= 1, got {getattr(self, name)}")
        for name in ("l1_weight", "gan_weight", "eq_weight", "warp_weight", "max_shift_px"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"TrainConfig.{name} must be >= 0, got {getattr(self, name)}")
        if self.crop < 24:
            raise ValueError(f"TrainConfig.crop must be >= 24 px (the losses ignore an 8-px border), got {self.crop}")


@dataclass
class TrainResult:
    """What :func:`train_cgan` made."""

    weights_path: Path
    card_path: Path
    steps_done: int
    best_val: dict[str, float]
    test: dict[str, float] | None
    history: list[dict[str, Any]]
    stopped_early: bool


def load_dataset(config: TrainConfig) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """``{"train": (inputs, targets), "val": ..., "test": ...}`` float32 (N, H, W, 3) arrays.

    Synthetic pairs come from disjoint seed ranges: training pairs of ``crop + 16`` px (random
    crops) with their neighbour views and flows in ``"train_nb"``, validation and test images
    of ``eval_size`` px; ``"test"`` from the training renderer's test seeds and
    ``"test_heldout"`` from the held-out renderer variant.  Real pairs (``pairs_folder``) are
    split 90/10 by sorted name into train/val and have no test part.  Real images larger than
    the crop are cut into non-overlapping crop tiles.
    """
    if config.pairs_folder:
        pairs = load_pair_folder(config.pairs_folder)
        tiles_in, tiles_ref = [], []
        c = config.crop
        for p in pairs:
            rows, cols = p.input.shape[:2]
            if rows < c or cols < c:
                raise ValueError(f"real pair {p.name!r} ({rows}x{cols}) is smaller than the crop {c}")
            for y in range(0, rows - c + 1, c):
                for x in range(0, cols - c + 1, c):
                    tiles_in.append(p.input[y:y + c, x:x + c])
                    tiles_ref.append(p.target[y:y + c, x:x + c])
        n = len(tiles_in)
        n_val = max(1, n // 10) if n > 1 else 0
        inp, ref = np.stack(tiles_in), np.stack(tiles_ref)
        if n_val == 0:
            raise ValueError(f"{config.pairs_folder}: need at least 2 crops of {c} px for a validation split")
        return {"train": (inp[n_val:], ref[n_val:]), "val": (inp[:n_val], ref[:n_val])}
    data = {}
    train = make_pairs(split_seeds("train", config.n_train), (config.crop + 16, config.crop + 16),
                       progress=config.progress, with_neighbour=True)
    data["train"] = stack_pairs(train)
    data["train_nb"] = stack_neighbours(train)
    shape = (config.eval_size, config.eval_size)
    data["val"] = stack_pairs(make_pairs(split_seeds("val", config.n_val), shape, progress=config.progress))
    if config.n_test:
        for split, variant in (("test", "train"), ("test_heldout", "heldout")):
            data[split] = stack_pairs(make_pairs(split_seeds("test", config.n_test), shape, progress=config.progress,
                                                 variant=variant))
    return data


def _cached_dataset(config: TrainConfig, out: Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """:func:`load_dataset`, cached in ``out/dataset.npz`` so that a resumed run skips rendering.

    The cache is keyed by the generator versions and the data settings; inputs are stored as
    8-bit levels (exactly what the camera model produces), targets as float32.
    """
    key = json.dumps({**describe_generator(), "crop": config.crop, "eval_size": config.eval_size,
                      "n": [config.n_train, config.n_val, config.n_test], "folder": config.pairs_folder}, sort_keys=True)
    path = out / "dataset.npz"
    splits = ("train", "val", "test", "test_heldout")
    if path.is_file():
        with np.load(path) as z:
            if str(z["key"]) == key:
                data = {split: (z[f"{split}_in"].astype(np.float32) / np.float32(255.0), z[f"{split}_ref"])
                        for split in splits if f"{split}_in" in z}
                if "nb_in" in z:
                    data["train_nb"] = (z["nb_in"].astype(np.float32) / np.float32(255.0), z["nb_flow"])
                return data
    data = load_dataset(config)
    arrays = {"key": np.array(key)}
    for split, (inp, ref) in data.items():
        levels = np.round(inp * 255.0)
        if not np.allclose(levels / 255.0, inp, atol=1e-6):  # real 16-bit pairs: do not cache lossy
            return data
        if split == "train_nb":
            arrays["nb_in"], arrays["nb_flow"] = levels.astype(np.uint8), ref.astype(np.float32)
        else:
            arrays[f"{split}_in"] = levels.astype(np.uint8)
            arrays[f"{split}_ref"] = ref.astype(np.float32)
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    atomic_save_bytes(path, buf.getvalue())
    out_data = {split: (arrays[f"{split}_in"].astype(np.float32) / np.float32(255.0), arrays[f"{split}_ref"])
                for split in data if split != "train_nb"}
    if "train_nb" in data:
        out_data["train_nb"] = (arrays["nb_in"].astype(np.float32) / np.float32(255.0), arrays["nb_flow"])
    return out_data


def _augment(x: np.ndarray, y: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    k = int(rng.integers(0, 4))
    flip = bool(rng.integers(0, 2))
    x, y = np.rot90(x, k, axes=(0, 1)), np.rot90(y, k, axes=(0, 1))
    if flip:
        x, y = x[:, ::-1], y[:, ::-1]
    return x, y


def _batch(data: tuple[np.ndarray, np.ndarray], rng: np.random.Generator, size: int, crop: int,
           neighbours: tuple[np.ndarray, np.ndarray] | None = None
           ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None, torch.Tensor | None]:
    """Random crops (input, target[, neighbour view, flow]) in [-1, 1] (flow in px, (dy, dx)).

    Pairs with neighbour views are not flipped or rotated (the flow would have to turn with
    them; the renderer draws the light's azimuth uniformly anyway).
    """
    inp, ref = data
    idx = rng.integers(0, len(inp), size)
    xs, ys, ns, fs = [], [], [], []
    for i in idx:
        h, w = inp.shape[1:3]
        oy, ox = int(rng.integers(0, h - crop + 1)), int(rng.integers(0, w - crop + 1))
        win = (slice(oy, oy + crop), slice(ox, ox + crop))
        if neighbours is None:
            x, y = _augment(inp[i][win], ref[i][win], rng)
        else:
            x, y = inp[i][win], ref[i][win]
            ns.append(neighbours[0][i][win])
            fs.append(neighbours[1][i][win])
        xs.append(x)
        ys.append(y)

    def to_t(a: list[np.ndarray], scale: bool = True) -> torch.Tensor:
        t = torch.from_numpy(np.ascontiguousarray(np.stack(a))).permute(0, 3, 1, 2)
        return t * 2.0 - 1.0 if scale else t

    if neighbours is None:
        return to_t(xs), to_t(ys), None, None
    return to_t(xs), to_t(ys), to_t(ns), to_t(fs, scale=False)


def torch_fourier_shift(x: torch.Tensor, dy: torch.Tensor, dx: torch.Tensor, pad: int = 16) -> torch.Tensor:
    """Shift each image of ``x`` (N, C, H, W) by (``dy[n]``, ``dx[n]``) px: ``out(p) = x(p - delta)``.

    The Fourier shift theorem on the reflect-padded image (``pad`` px; the circular wrap then
    joins continuous edges, so it rings little), cropped back; Nyquist bins dropped.
    """
    n, c, h, w = x.shape
    xp = nn.functional.pad(x, (pad, pad, pad, pad), mode="reflect")
    hp, wp = h + 2 * pad, w + 2 * pad
    ky = torch.fft.fftfreq(hp, dtype=x.dtype).view(1, 1, hp, 1)
    kx = torch.fft.fftfreq(wp, dtype=x.dtype).view(1, 1, 1, wp)
    phase = -2 * np.pi * (ky * dy.view(n, 1, 1, 1) + kx * dx.view(n, 1, 1, 1))
    keep = torch.ones(1, 1, hp, wp, dtype=x.dtype)
    if hp % 2 == 0:
        keep[:, :, hp // 2, :] = 0
    if wp % 2 == 0:
        keep[:, :, :, wp // 2] = 0
    spec = torch.fft.fft2(xp) * torch.polar(keep, phase)
    return torch.fft.ifft2(spec).real[:, :, pad:pad + h, pad:pad + w]


def warp_by_flow(x: torch.Tensor, flow: torch.Tensor) -> torch.Tensor:
    """``x(q + flow(q))`` (N, C, H, W), flow (N, 2, H, W) as (dy, dx) px, bicubic, reflecting borders."""
    n, _, h, w = x.shape
    qy, qx = torch.meshgrid(torch.arange(h, dtype=x.dtype), torch.arange(w, dtype=x.dtype), indexing="ij")
    gx = 2.0 * (qx + flow[:, 1]) / (w - 1) - 1.0
    gy = 2.0 * (qy + flow[:, 0]) / (h - 1) - 1.0
    return nn.functional.grid_sample(x, torch.stack([gx, gy], dim=-1), mode="bicubic", padding_mode="reflection",
                                     align_corners=True)


_LOSS_MARGIN = 8  # px of each crop's border left out of the equivariance and warp losses


def _interior(t: torch.Tensor) -> torch.Tensor:
    m = _LOSS_MARGIN
    return t[:, :, m:-m, m:-m]


def equivariance_loss(g_shifted: torch.Tensor, g_plain: torch.Tensor, dy: torch.Tensor, dx: torch.Tensor) -> torch.Tensor:
    """Mean ``|G(S x) - S G(x)|`` over the interior, in [0, 1] units (images in [-1, 1])."""
    return (_interior(g_shifted) - _interior(torch_fourier_shift(g_plain, dy, dx))).abs().mean() * 0.5


def warp_loss(g_neighbour: torch.Tensor, g_plain: torch.Tensor, flow: torch.Tensor) -> torch.Tensor:
    """Mean ``|G(x_n) - W_flow(G(x))|`` over the interior, in [0, 1] units."""
    return (_interior(g_neighbour) - _interior(warp_by_flow(g_plain, flow))).abs().mean() * 0.5


def _evaluate(generator: UNetGenerator, data: tuple[np.ndarray, np.ndarray], transfer: bool = False
              ) -> dict[str, float]:
    from depth.illumination.shift_transfer import shift_transfer

    out = run_generator(generator, data[0], batch_size=16)
    m = batch_metrics(out, data[1])
    result = {k: float(np.mean(v)) for k, v in m.items()}
    if transfer and min(data[0].shape[1:3]) >= 48:  # the estimate leaves out a 16-px border
        st = shift_transfer(lambda v: run_generator(generator, v, batch_size=16), data[0][:4])
        result |= {f"transfer_{k}": v for k, v in st.items()}
    generator.train()
    return result


def _to_bytes(obj: Any) -> bytes:
    buf = io.BytesIO()
    torch.save(obj, buf)
    return buf.getvalue()


def _rng_state(rng: np.random.Generator) -> str:
    return json.dumps(rng.bit_generator.state)


def _set_rng_state(rng: np.random.Generator, state: str) -> None:
    rng.bit_generator.state = json.loads(state)


def train_cgan(config: TrainConfig, data: dict[str, tuple[np.ndarray, np.ndarray]] | None = None,
               log: Callable[[str], None] | None = None) -> TrainResult:
    """Train (or resume) the CGAN; see the module docstring.  Deterministic from ``config.seed``."""
    log = log or (lambda s: None)
    out = Path(config.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ckpt_path = out / "checkpoint.pt"
    torch.set_num_threads(config.threads)
    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    t_data = time.perf_counter()
    data = data if data is not None else _cached_dataset(config, out)
    data_s = time.perf_counter() - t_data
    for split in ("train", "val"):
        if split not in data or len(data[split][0]) == 0:
            raise ValueError(f"training needs a non-empty {split} set")

    g, d = UNetGenerator(config.generator), PatchDiscriminator(config.discriminator)
    init_weights(g)
    init_weights(d)
    opt_g = torch.optim.Adam(g.parameters(), lr=config.lr, betas=(config.beta1, config.beta2))
    opt_d = torch.optim.Adam(d.parameters(), lr=config.lr, betas=(config.beta1, config.beta2))
    bce = nn.BCEWithLogitsLoss()
    step, history, best, best_state, bad_vals, elapsed = 0, [], None, None, 0, 0.0
    if config.resume and ckpt_path.is_file():
        check_zip_sizes(ckpt_path, MAX_WEIGHTS_BYTES, what="training checkpoint")  # before torch reads it
        ck = torch.load(ckpt_path, map_location="cpu", weights_only=True)
        if ck.get("generator_config") != asdict(config.generator):
            raise ValueError(f"{ckpt_path}: checkpoint of another architecture {ck.get('generator_config')}")
        g.load_state_dict(ck["g"])
        d.load_state_dict(ck["d"])
        opt_g.load_state_dict(ck["opt_g"])
        opt_d.load_state_dict(ck["opt_d"])
        step, history, bad_vals, elapsed = int(ck["step"]), json.loads(ck["history"]), int(ck["bad_vals"]), float(ck["elapsed_s"])
        best = json.loads(ck["best"]) if ck["best"] else None
        best_state = ck.get("best_g")
        _set_rng_state(rng, ck["rng"])
        torch.set_rng_state(ck["torch_rng"])
        log(f"resumed from {ckpt_path} at step {step}")

    def save_checkpoint() -> None:
        atomic_save_bytes(ckpt_path, _to_bytes({
            "g": g.state_dict(), "d": d.state_dict(), "opt_g": opt_g.state_dict(), "opt_d": opt_d.state_dict(),
            "step": step, "history": json.dumps(history), "bad_vals": bad_vals, "elapsed_s": elapsed,
            "best": json.dumps(best) if best else "", "best_g": best_state, "rng": _rng_state(rng),
            "torch_rng": torch.get_rng_state(), "generator_config": asdict(config.generator),
        }))

    interrupted = {"flag": False, "signum": signal.SIGINT}

    def on_term(signum, frame):  # noqa: ARG001 - signal handler signature
        if not interrupted["flag"]:
            interrupted.update(flag=True, signum=signum)

    # SIGTERM, SIGHUP and Ctrl-C (SIGINT) stop at the end of the current step, so the checkpoint
    # is always of a whole step; the command then exits 128 + the signal (palpation.stop_signals)
    stop_signals = [signal.SIGTERM, signal.SIGINT] + ([signal.SIGHUP] if hasattr(signal, "SIGHUP") else [])
    old_handlers = {sig: signal.signal(sig, on_term) for sig in stop_signals} if _main_thread() else {}
    g.train()
    d.train()
    stopped_early = False
    bar = None
    if config.progress:
        from tqdm import tqdm

        bar = tqdm(total=config.steps, initial=step, desc="train-cgan", unit="step")
    window: list[tuple[float, float, float]] = []
    t0 = time.perf_counter() - elapsed
    try:
        while step < config.steps and not stopped_early:
            for opt in (opt_g, opt_d):
                for group in opt.param_groups:
                    group["lr"] = config.lr * _lr_factor(step, config)
            x, y, xn, flow = _batch(data["train"], rng, config.batch_size, config.crop, data.get("train_nb"))
            n = len(x)
            delta = (torch.rand(2, n) * 2 - 1) * config.max_shift_px
            parts = [x, torch_fourier_shift(x, delta[0], delta[1])] + ([xn] if xn is not None else [])
            out_all = g(torch.cat(parts))
            fake, fake_shifted = out_all[:n], out_all[n:2 * n]
            opt_d.zero_grad(set_to_none=True)
            real_logit, fake_logit = d(x, y), d(x, fake.detach())
            loss_d = 0.5 * (bce(real_logit, torch.ones_like(real_logit)) + bce(fake_logit, torch.zeros_like(fake_logit)))
            loss_d.backward()
            opt_d.step()
            opt_g.zero_grad(set_to_none=True)
            fake_logit = d(x, fake)
            loss_gan = bce(fake_logit, torch.ones_like(fake_logit))
            loss_l1 = (fake - y).abs().mean() * 0.5  # images in [-1, 1]: report L1 in [0, 1] units
            loss_eq = equivariance_loss(fake_shifted, fake, delta[0], delta[1])
            loss_warp = warp_loss(out_all[2 * n:], fake, flow) if xn is not None else torch.zeros(())
            (config.gan_weight * loss_gan + config.l1_weight * loss_l1 + config.eq_weight * loss_eq
             + config.warp_weight * loss_warp).backward()
            opt_g.step()
            step += 1
            window.append((loss_d.item(), loss_gan.item(), loss_l1.item(), loss_eq.item(), loss_warp.item()))
            if bar is not None:
                bar.update(1)
                bar.set_postfix(l1=f"{np.mean([w[2] for w in window[-50:]]):.4f}")
            if step % config.val_every == 0 or step == config.steps:
                val = _evaluate(g, data["val"], transfer=config.transfer_every_val)
                mean = np.mean(window, axis=0)
                window = []
                elapsed = time.perf_counter() - t0
                entry = {"step": step, "time_s": round(elapsed, 1), "loss_d": float(mean[0]), "loss_g_gan": float(mean[1]),
                         "loss_l1": float(mean[2]), "loss_eq": float(mean[3]), "loss_warp": float(mean[4]),
                         **{f"val_{k}": v for k, v in val.items()}}
                history.append(entry)
                if best is None or val["fitted_psnr"] > best["fitted_psnr"] + config.min_delta_db:
                    best, bad_vals = dict(val, step=step), 0
                    best_state = {k: v.detach().clone() for k, v in g.state_dict().items()}
                else:
                    bad_vals += 1
                    stopped_early = bad_vals >= config.patience
                log(json.dumps(entry))
                if stopped_early:
                    log(f"early stop at step {step}: no validation fitted-PSNR gain for {bad_vals} validations")
            if step % config.checkpoint_every == 0 or interrupted["flag"]:
                elapsed = time.perf_counter() - t0
                save_checkpoint()
            if interrupted["flag"]:
                raise _stop_exception(interrupted["signum"])
    except KeyboardInterrupt:
        elapsed = time.perf_counter() - t0
        save_checkpoint()
        log(f"interrupted at step {step}; checkpoint saved to {ckpt_path} (resume with --resume)")
        raise
    finally:
        if bar is not None:
            bar.close()
        for sig, handler in old_handlers.items():
            signal.signal(sig, handler)
    elapsed = time.perf_counter() - t0
    save_checkpoint()
    if best_state is not None:
        g.load_state_dict(best_state)
    g.eval()
    test = _evaluate(g, data["test"], transfer=True) if "test" in data and len(data["test"][0]) else None
    if test is not None and "test_heldout" in data:
        test = {"train_renderer": test, "heldout_renderer": _evaluate(g, data["test_heldout"], transfer=True)}
    g.eval()
    weights = out / "generator.pt"
    card = _model_card(config, step, elapsed, data_s, history, best, test, stopped_early, data)
    save_generator(g, weights, extra={"card": json.dumps(card)})
    card_path = write_model_card(card, out)
    return TrainResult(weights, card_path, step, best or {}, test, history, stopped_early)


def _lr_factor(step: int, config: TrainConfig) -> float:
    """pix2pix's linear policy: constant, then linearly to zero over the last part of training."""
    start = config.decay_from * config.steps
    if step < start:
        return 1.0
    return max(0.0, 1.0 - (step - start) / max(config.steps - start, 1.0))


class TrainingStopped(KeyboardInterrupt):
    """Training stopped by the signal ``signum`` after a whole step (its checkpoint saved): a
    ``KeyboardInterrupt`` as Ctrl-C's, carrying the signal so that the ``palpate`` command exits
    128 + it (``palpation.stop_signals.exit_status`` reads ``signum``)."""

    def __init__(self, signum: int) -> None:
        self.signum = int(signum)
        super().__init__(signal.Signals(self.signum).name)


def _stop_exception(signum: int) -> KeyboardInterrupt:
    """Ctrl-C as Python raises it, any other stop signal as :class:`TrainingStopped`."""
    return KeyboardInterrupt() if signum == signal.SIGINT else TrainingStopped(signum)


def _main_thread() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()


def _model_card(config: TrainConfig, step: int, elapsed: float, data_s: float, history: list, best: dict | None,
                test: dict | None, stopped_early: bool, data: dict) -> dict[str, Any]:
    cfg = asdict(config)
    cfg.pop("out_dir")
    return {
        "model": "shift-equivariant U-Net generator of a pix2pix CGAN (depth.illumination.cgan.UNetGenerator, "
                 "file version 3: blur-pool down-sampling, binomial up-sampling + 3x3 conv, reflect padding; head: "
                 + ("a smooth per-channel gain and tone-exponent field applied to the input"
                    if config.generator.output == "gain" else "the image") + ")",
        "losses": {"gan": config.gan_weight, "l1": config.l1_weight, "equivariance": config.eq_weight,
                   "warp_consistency": config.warp_weight, "max_shift_px": config.max_shift_px},
        "generator_config": asdict(config.generator),
        "discriminator_config": asdict(config.discriminator),
        "data": ({"source": "real pairs", "folder": config.pairs_folder} if config.pairs_folder else
                 {"source": "synthetic (depth.synthetic.skin_images)", **describe_generator(),
                  "train_seeds": [split_seeds("train", config.n_train)[0], split_seeds("train", config.n_train)[-1]],
                  "val_seeds": [split_seeds("val", config.n_val)[0], split_seeds("val", config.n_val)[-1]],
                  "test_seeds": ([split_seeds("test", config.n_test)[0], split_seeds("test", config.n_test)[-1]]
                                 if config.n_test else None)}),
        "sizes": {k: int(len(v[0])) for k, v in data.items()},
        "training": cfg | {"generator": None, "discriminator": None},
        "steps_done": step,
        "stopped_early": stopped_early,
        "train_time_s": round(elapsed, 1),
        "data_time_s": round(data_s, 1),
        "torch_threads": config.threads,
        "torch_version": torch.__version__,
        "final_losses": ({k: history[-1][k] for k in ("loss_d", "loss_g_gan", "loss_l1", "loss_eq", "loss_warp")
                          if k in history[-1]} if history else None),
        "best_validation": best,
        "test": test,
        "history": history,
    }


def write_model_card(card: dict[str, Any], out_dir: str | os.PathLike) -> Path:
    """Write ``model_card.json`` and ``model_card.md`` into ``out_dir``; returns the JSON path."""
    out = Path(out_dir)
    path = out / "model_card.json"
    with atomic_write(path, "w") as fh:
        json.dump(card, fh, indent=2, default=str)
    g = card["generator_config"]
    lines = [
        "# Model card: illumination-insensitive skin generator (pix2pix CGAN, shift-equivariant U-Net)", "",
        *([f"- Note: {card['note']}"] if card.get("note") else []),
        f"- Model: {card.get('model')}",
        f"- Architecture: U-Net of {g['depth']} levels, widths {g['base_width']}..{g['max_width']} (the paper's "
        f"pix2pix U-Net narrowed for CPU training), {g['padding']} padding; PatchGAN D {card['discriminator_config']}",
        f"- Losses (weights): {card.get('losses')}",
        f"- Data: {card['data']}",
        f"- Sizes: {card['sizes']}",
        f"- Steps: {card['steps_done']} (early stop: {card['stopped_early']}), "
        f"training wall time on the CPU {card['train_time_s']} s on {card['torch_threads']} thread(s) of a shared 2-core machine, "
        f"torch {card['torch_version']}",
        f"- Final losses (mean over the last validation window): {card['final_losses']}",
        f"- Best validation (training renderer, val seeds; chosen on fitted PSNR): {card['best_validation']}",
        f"- Test (test seeds, used for nothing else; train_renderer and the held-out heldout_renderer): {card['test']}",
        "", "| step | time s | loss D | loss G (GAN) | L1 | equivariance | warp | val SSIM | val PSNR dB | "
        "val fitted PSNR dB | val detail SSIM | val transfer 0.2-0.3 | val transfer 0.3-0.45 |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    nan = float("nan")
    for h in card["history"]:
        lines.append(f"| {h['step']} | {h['time_s']} | {h['loss_d']:.3f} | {h['loss_g_gan']:.3f} | {h['loss_l1']:.4f} "
                     f"| {h.get('loss_eq', nan):.4f} | {h.get('loss_warp', nan):.4f} "
                     f"| {h['val_ssim']:.3f} | {h['val_psnr']:.2f} | {h.get('val_fitted_psnr', nan):.2f} "
                     f"| {h.get('val_detail_ssim', nan):.3f} | {h.get('val_transfer_0.2-0.3', nan):.3f} "
                     f"| {h.get('val_transfer_0.3-0.45', nan):.3f} |")
    with atomic_write(out / "model_card.md", "w") as fh:
        fh.write("\n".join(lines) + "\n")
    return path


def export_checkpoint(checkpoint: str | os.PathLike, out_dir: str | os.PathLike, config: TrainConfig | None = None,
                      note: str = "exported from a checkpoint") -> Path:
    """Write the best generator of a (possibly interrupted) run's checkpoint with its model card.

    Used when a run is stopped before its end: the checkpoint holds the best validation
    generator and the history.  No test metrics are computed here (they come from
    ``palpate eval-illumination``).
    """
    check_zip_sizes(checkpoint, MAX_WEIGHTS_BYTES, what="training checkpoint")  # before torch reads it
    ck = torch.load(checkpoint, map_location="cpu", weights_only=True)
    cfg = config or TrainConfig()
    gcfg = GeneratorConfig(**ck["generator_config"])
    cfg = replace(cfg, generator=gcfg)
    g = UNetGenerator(gcfg)
    g.load_state_dict(ck["best_g"] if ck.get("best_g") else ck["g"])
    history = json.loads(ck["history"])
    best = json.loads(ck["best"]) if ck["best"] else None
    card = _model_card(cfg, int(ck["step"]), float(ck["elapsed_s"]), 0.0, history, best, None, False, {})
    card["note"] = note
    out = Path(out_dir)
    save_generator(g.eval(), out / "generator.pt", extra={"card": json.dumps(card)})
    write_model_card(card, out)
    return out / "generator.pt"


def small_config(**overrides: Any) -> TrainConfig:
    """A tiny configuration for tests and smoke runs."""
    base = TrainConfig(steps=20, batch_size=4, crop=32, n_train=8, n_val=4, n_test=0, val_every=10,
                       checkpoint_every=10, threads=1, progress=False, eval_size=48,
                       generator=GeneratorConfig(base_width=8, max_width=16, depth=3),
                       discriminator=DiscriminatorConfig(base_width=8, n_layers=2))
    return replace(base, **overrides)

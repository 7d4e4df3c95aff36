"""``palpate train-cgan``: train the pix2pix generator (Sec. 3.1 of Ko et al. 2018).

Synthetic pairs from the domain-randomised renderer of ``depth.synthetic.skin_images`` by default
(with light-field view pairs for the warp-consistency loss), or real pairs with ``--pairs DIR``
(``DIR/input/*`` + ``DIR/reference/*``).  Losses: GAN + L1 + equivariance to sub-pixel shifts +
warp consistency (issue 11).  Progress on stderr, validation every ``--val-every``
steps, checkpoints in ``--out``, ``--resume`` after an interruption, early stopping; the best
generator and its model card end up in ``--out``.
"""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default="runs/cgan", help="output folder (checkpoint, generator.pt, model card)")
    parser.add_argument("--steps", type=int, default=4000)
    parser.add_argument("--batch-size", type=int, default=8)
    parser.add_argument("--crop", type=int, default=64, help="training crop size (px)")
    parser.add_argument("--n-train", type=int, default=1500, help="synthetic training pairs")
    parser.add_argument("--n-val", type=int, default=32)
    parser.add_argument("--n-test", type=int, default=32,
                        help="test pairs per renderer variant (train, heldout), scored once for the model card")
    parser.add_argument("--eval-size", type=int, default=96, help="validation / test image size (px)")
    parser.add_argument("--pairs", default=None, help="folder of real pairs (input/ + reference/)")
    parser.add_argument("--val-every", type=int, default=200)
    parser.add_argument("--checkpoint-every", type=int, default=200)
    parser.add_argument("--patience", type=int, default=8, help="validations without PSNR gain before stopping")
    parser.add_argument("--l1-weight", type=float, default=100.0)
    parser.add_argument("--gan-weight", type=float, default=1.0)
    parser.add_argument("--eq-weight", type=float, default=100.0, help="weight of the sub-pixel shift equivariance loss")
    parser.add_argument("--warp-weight", type=float, default=50.0, help="weight of the view-pair warp-consistency loss")
    parser.add_argument("--lr", type=float, default=2e-4)
    parser.add_argument("--base-width", type=int, default=16)
    parser.add_argument("--max-width", type=int, default=64)
    parser.add_argument("--depth", type=int, default=4, help="U-Net levels (the first at full resolution)")
    parser.add_argument("--output", choices=("gain", "image"), default="gain",
                        help="what the generator predicts: a smooth gain/tone field applied to the input (default; "
                             "keeps the input's texture and parallax) or the image itself (the paper's pix2pix)")
    parser.add_argument("--gain-smoothing", type=int, default=1,
                        help="binomial passes (sigma 1 px each) smoothing the gain field")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1,
                        help="torch threads (default 1: on a shared 2-core machine 2 threads ran 6x slower)")
    parser.add_argument("--resume", action="store_true", help="continue from OUT/checkpoint.pt")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    import json
    import sys

    from depth.illumination.cgan import GeneratorConfig
    from depth.illumination.cgan_train import TrainConfig, train_cgan

    config = TrainConfig(
        out_dir=args.out, steps=args.steps, batch_size=args.batch_size, crop=args.crop, n_train=args.n_train,
        n_val=args.n_val, n_test=args.n_test if not args.pairs else 0, pairs_folder=args.pairs,
        val_every=args.val_every, checkpoint_every=args.checkpoint_every, patience=args.patience,
        l1_weight=args.l1_weight, gan_weight=args.gan_weight, eq_weight=args.eq_weight, warp_weight=args.warp_weight,
        eval_size=args.eval_size, lr=args.lr, seed=args.seed, threads=args.threads, resume=args.resume,
        progress=not args.quiet,
        generator=GeneratorConfig(base_width=args.base_width, max_width=args.max_width, depth=args.depth,
                                  output=args.output, gain_smoothing=args.gain_smoothing),
    )

    def log(line: str) -> None:
        print(line, file=sys.stderr if not line.startswith("{") else sys.stdout, flush=True)

    result = train_cgan(config, log=log)
    print(json.dumps({"weights": str(result.weights_path), "card": str(result.card_path), "steps": result.steps_done,
                      "best_val": result.best_val, "test": result.test, "stopped_early": result.stopped_early}))
    return 0

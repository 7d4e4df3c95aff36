"""``palpate depth LIGHTFIELD -o OUT.npz``: light field -> disparity -> heightfield (Sec. 3.4).

Reads any format ``depth.lightfield.read.read_lightfield`` knows (HCI folder, sub-aperture folder, .npz,
Lytro .lfp/.lfr, ESLF), runs ``depth.pipeline.estimate`` with a progress bar per stage, and
writes the heightfield ``.npz`` (``z`` m, ``z_std_m`` each cell's 1σ in m, ``spacing_m``,
``metadata``, ``disparity`` px of the centre view), a PNG preview (disparity + shaded relief) and,
on request, a mesh.  Views the pipeline cannot use are named in a warning and left out.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from depth.pipeline import PRESETS, STAGES

SHIFTS = ("auto", "phase", "sinc", "cubic", "linear")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("lightfield", type=Path, help="light field: folder of views, .npz, .lfp/.lfr, ESLF .png")
    parser.add_argument("-o", "--output", type=Path, required=True, help="heightfield .npz to write")
    parser.add_argument("--white-image", default=None, help="white image of a raw .lfp / lenslet image")
    parser.add_argument("--white-images", default=None, help="camera calibration folder (MOD_*) of a raw .lfp")
    parser.add_argument("--disparity-range", nargs=2, type=float, metavar=("MIN", "MAX"),
                        help="disparity range in px (default: the file's metadata, else a coarse sweep of the data)")
    parser.add_argument("--labels", type=int, default=None, help="number of disparity labels (default: metadata n_labels, else 25)")
    parser.add_argument("--method", choices=sorted(PRESETS), default="paper",
                        help="paper (default), fast, jeon or wta_mu1 (baselines), plain_wta (reference)")
    parser.add_argument("--shift", choices=SHIFTS, default=None, help="sub-pixel shift (default auto: Eq. 5's phase shift, cubic where the views clip)")
    parser.add_argument("--threads", type=int, default=None, help="threads over the views (default: all cores)")
    parser.add_argument("--compute", choices=("auto", "cpu", "cuda"), default="auto",
                        help="cost stage on the GPU (cuda) or the CPU cores (cpu); auto: CUDA when torch sees a GPU")
    parser.add_argument("--view-radius", type=int, default=None,
                        help="use only views within this many steps of the centre (default: all)")
    parser.add_argument("--normalise", default=None, help="illumination normalisation method (default identity)")
    parser.add_argument("--guide", default=None,
                        help="normalisation of the guide image of the cost filter and texture mask, e.g. cgan "
                             "(the paper's CGAN output; better under grazing light); default none: the matched "
                             "centre view")
    parser.add_argument("--photometric", choices=("none", "gain", "lowpass", "lowpass_naive", "poly"), default=None,
                        help="flat-fielding of the views against the centre (default: the method's; paper: poly)")
    parser.add_argument("--photometric-degree", type=int, default=None,
                        help="total degree of the flat-field's log-gain polynomial (default 4; 2 is the "
                             "round-4 quadratic, which follows a lenslet camera's moving falloff less well)")
    parser.add_argument("--photometric-passes", type=int, default=None,
                        help="flat-field passes, each on the previous one's output (default 2)")
    parser.add_argument("--zncc-weight", type=float, default=None,
                        help="share of the ZNCC term in C_mu, 0..1 (default: the method's; paper 0.85, baselines 0)")
    parser.add_argument("--detail-cost", choices=("auto", "c_mu", "luminance"), default=None,
                        help="cost of the detail-keeping sub-label refinement (default auto: the grey image's for "
                             "views decoded from a lenslet image, which carry a validity map; else C_mu)")
    parser.add_argument("--hole-fill", choices=("raise", "symmetric", "confidence"), default=None,
                        help="hole-filling rule (default symmetric; raise = the paper as read)")
    parser.add_argument("--spacing-um", type=float, default=None, help="object-side pixel size, micrometres")
    parser.add_argument("--depth-per-disparity-um", type=float, default=None,
                        help="height per pixel of disparity, micrometres")
    parser.add_argument("--curvature-calibration", type=Path, default=None,
                        help="field-curvature calibration file from depth.lightfield.calibrate")
    parser.add_argument("--preview", type=Path, default=None, help="PNG preview (default OUT.png)")
    parser.add_argument("--no-preview", action="store_true", help="write no PNG preview")
    parser.add_argument("--mesh", type=Path, default=None, help="also export a mesh (.stl, .ply or .obj)")
    parser.add_argument("--diagnostics", type=Path, default=None, help="write per-stage timings etc. as JSON")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


#: ``palpate depth`` options passed to :class:`depth.pipeline.DepthConfig` as they are (option -> field)
_PLAIN_OPTIONS = {"labels": "n_labels", "shift": "shift_method", "normalise": "normalise", "guide": "guide",
                  "photometric": "photometric", "photometric_degree": "photometric_poly_degree",
                  "photometric_passes": "photometric_passes", "zncc_weight": "zncc_weight", "hole_fill": "hole_fill_mode",
                  "detail_cost": "subpixel_detail_cost"}
#: options given in micrometres (option -> field in metres)
_MICROMETRE_OPTIONS = {"spacing_um": "spacing_m", "depth_per_disparity_um": "depth_per_disparity_m"}


def _config(args: argparse.Namespace):
    from depth.pipeline import preset

    overrides = {field: getattr(args, option) for option, field in _PLAIN_OPTIONS.items()
                 if getattr(args, option) is not None}
    overrides.update({field: getattr(args, option) * 1e-6 for option, field in _MICROMETRE_OPTIONS.items()
                      if getattr(args, option) is not None})
    if str(overrides.get("guide", "")).lower() == "none":
        overrides["guide"] = None
    overrides["compute"] = args.compute
    if args.disparity_range is not None:
        overrides["disp_min"], overrides["disp_max"] = args.disparity_range
    for option, field in (("threads", "threads"), ("view_radius", "view_radius")):
        value = getattr(args, option)
        if value is not None:
            if value < 1:
                raise ValueError(f"--{option.replace('_', '-')} must be >= 1, got {value}")
            overrides[field] = value
    if args.curvature_calibration is not None:
        overrides["curvature_calibration"] = str(args.curvature_calibration)
    return preset(args.method, **overrides)


def run(args: argparse.Namespace) -> int:
    import numpy as np
    from tqdm import tqdm

    from depth.estimation.allocator import tune_malloc
    from depth.estimation.heightfield import export_mesh, save_heightfield, save_preview_png
    from depth.lightfield.read import read_lightfield
    from depth.estimation.metrics import disparity_metrics
    from depth.pipeline import estimate

    if args.output.suffix.lower() != ".npz":
        raise ValueError(f"--output must end in .npz, got {args.output.name!r}")
    config = _config(args)
    tune_malloc()  # glibc thresholds for the cost stage's buffers (opt-in: PALPATE_MALLOC_TUNING=1)
    if config.compute == "cuda":  # refuse before the light field is read
        from depth.estimation.cost_batched import resolve_device

        resolve_device("cuda")
    options = {key: value for key, value in (("white_image", args.white_image),
                                             ("white_images", args.white_images)) if value}
    if options or args.lightfield.suffix.lower() in (".lfp", ".lfr"):
        options["progress"] = not args.quiet  # the raw decoder's own bar
    lf = read_lightfield(args.lightfield, **options)
    bar = tqdm(total=len(STAGES), desc="depth", unit="stage", disable=args.quiet, file=sys.stderr)
    seen: set[str] = set()

    def progress(stage: str, fraction: float) -> None:
        bar.set_postfix_str(f"{stage} {100 * fraction:.0f}%")
        if fraction >= 1.0 and stage not in seen:
            seen.add(stage)
            bar.update()

    disparity, hf, diag = estimate(lf, config, progress=progress)
    bar.update(len(STAGES) - bar.n)
    bar.close()
    save_heightfield(hf, args.output, extra_arrays={"disparity": disparity})
    written = [str(args.output)]
    if not args.no_preview:
        preview = args.preview or args.output.with_suffix(".png")
        save_preview_png(hf, preview, title=f"{args.lightfield.name} ({args.method})", disparity=disparity)
        written.append(str(preview))
    if args.mesh is not None:
        export_mesh(hf, args.mesh)
        written.append(str(args.mesh))
    if lf.ground_truth is not None:
        diag["metrics_vs_ground_truth"] = disparity_metrics(disparity, lf.ground_truth)
    if args.diagnostics is not None:
        from depth.fileio import atomic_save_bytes

        atomic_save_bytes(args.diagnostics, json.dumps(diag, indent=1, default=str).encode("utf-8"))
        written.append(str(args.diagnostics))
    stages = ", ".join(f"{k} {v['time_s']:.2f}s" for k, v in diag["stages"].items())
    std = "" if hf.z_std_m is None else f", median 1σ {float(np.median(hf.z_std_m)) * 1e6:.1f} µm"
    print(f"disparity {float(disparity.min()):.3f}..{float(disparity.max()):.3f} px "
          f"({diag['n_labels']} labels over [{diag['disp_min']:.3g}, {diag['disp_max']:.3g}], {diag['range_source']}); "
          f"relief {float(hf.z.max()) * 1e6:.1f} µm{std}; {diag['total_time_s']:.1f} s ({stages})")
    if diag.get("excluded_views"):
        print("left out: " + "; ".join(f"view ({k}) {v}" for k, v in diag["excluded_views"].items()))
    if "metrics_vs_ground_truth" in diag:
        m = diag["metrics_vs_ground_truth"]
        print(f"vs ground truth: MSE×100 {m['mse_x100']:.3f}, BadPix(0.07) {m['badpix_007']:.3f}, "
              f"BadPix(0.03) {m['badpix_003']:.3f}")
    print("wrote " + ", ".join(written))
    return 0

"""Does the paper's illumination chain help depth?  ``python -m depth.bench.normalise``.

The paper (Sec. 3.1-3.2) feeds depth matching with CGAN-normalised views and uses the CGAN output
as the guidance image of its cost-slice filtering.  This benchmark measures each use on its own
(issue 11), on top of the matching the default pipeline has (``DepthConfig()``, the robust matching
of issue 10), on the scenes of ``--renderer`` (:data:`RENDERERS`): issue 10's paired-lighting
benchmark with its realistic camera (``cases-tuned``, the default, and ``cases-held-out``), the
light-field generator's own lights (``lightfield``), or the light fields of the CGAN renderer's
held-out variant (``heldout``, :func:`depth.synthetic.skin_images.render_lightfield`):

* ``matching alone`` - ``DepthConfig()``;
* ``normalise=X`` - views normalised by ``X`` for matching (the guide follows them);
* ``guide=X`` - the input's views matched, ``X`` of the centre view as the guide of the filter
  and the texture mask;
* ``chain`` - the paper's: views normalised by the fusion, the CGAN output as the guide;
* ``normalise-shared[-...]`` / ``chain-shared[-...]`` - the CGAN's correction of the centre view
  applied to every view (``normalise="cgan_shared"``, :mod:`depth.illumination.shared_correction`;
  ``-gain-s8``: its ``correction`` and ``sigma_px``; none: its defaults), alone and with
  ``guide="cgan"``.

Also the band shift transfer of the CGAN and the fusion on centre views of these scenes (and of
the shared correction between a view and its shifted copy, the centre's correction applied to both).
Writes a report (Markdown + JSON, via :func:`depth.report.write_report`)::

    python -m depth.bench.normalise [--size 160] [--seeds 1 2] [--renderer cases-tuned] [--variants ...]
        [--lights ...] [--weights FILE] [--report FILE.md]
"""

from __future__ import annotations

import argparse
import time
from typing import Any, Sequence

import numpy as np

from depth.estimation.metrics import disparity_metrics
from depth.pipeline import DepthConfig, estimate
from depth.lightfield.model import LightField
from depth.synthetic.lightfield import LIGHTS, SynthConfig, synthesize_lightfield

__all__ = ["VARIANTS", "LIGHTINGS", "RENDERERS", "DEFAULT_RENDERER", "SHARED_CANDIDATES", "render_scene", "run_benchmark", "texture_kept", "to_markdown", "main"]

#: Lighting name -> SynthConfig overrides: the lights of :mod:`depth.synthetic.lightfield` (the depth
#: benchmark's paired lighting: diffuse, directional, grazing, flash).
LIGHTINGS: dict[str, dict[str, Any]] = {name: {"light": name} for name in LIGHTS}

#: Variant id -> (label, DepthConfig overrides).
VARIANTS: dict[str, tuple[str, dict[str, Any]]] = {
    "matching": ("matching alone", {"guide": None}),
    "normalise-cgan": ("normalise=cgan", {"normalise": "cgan", "guide": None}),
    "normalise-fusion": ("normalise=fusion", {"normalise": "fusion", "guide": None}),
    "guide-cgan": ("guide=cgan", {"guide": "cgan"}),
    "guide-fusion": ("guide=fusion", {"guide": "fusion"}),
    "chain": ("chain (normalise=fusion, guide=cgan)", {"normalise": "fusion", "guide": "cgan"}),
}
#: The shared correction's candidates (``correction``, ``sigma_px``): the defaults of
#: :mod:`depth.illumination.shared_correction` were chosen among them on the tuned set only.
SHARED_CANDIDATES: dict[str, tuple[str, float]] = {
    "gain-s0": ("gain", 0.0), "gain-s4": ("gain", 4.0), "gain-s16": ("gain", 16.0),  # the defaults: gain, 8 px
    "tone-s0": ("tone", 0.0), "tone-s8": ("tone", 8.0), "ratio-s8": ("ratio", 8.0),
}
VARIANTS["normalise-shared"] = ("normalise=cgan_shared (gain, sigma 8 px: its defaults)",
                                {"normalise": "cgan_shared", "guide": None})
VARIANTS["chain-shared"] = ("chain (normalise=cgan_shared, guide=cgan)", {"normalise": "cgan_shared", "guide": "cgan"})
for _key, (_correction, _sigma) in SHARED_CANDIDATES.items():
    _shared = {"normalise": "cgan_shared", "normalise_options": {"correction": _correction, "sigma_px": _sigma}}
    VARIANTS[f"normalise-shared-{_key}"] = (f"normalise=cgan_shared ({_correction}, sigma {_sigma:g} px)",
                                            {**_shared, "guide": None})
    VARIANTS[f"chain-shared-{_key}"] = (f"chain (cgan_shared {_correction}, sigma {_sigma:g} px; guide=cgan)",
                                        {**_shared, "guide": "cgan"})
_METRICS = ("mse_x100", "badpix_007", "badpix_003", "wrinkle_fidelity")


#: Scene renderers -> their lights: ``cases-tuned`` / ``cases-held-out`` are issue 10's
#: paired-lighting benchmark (:func:`depth.bench.cases.make_scene`, camera ``vignetted`` of
#: :class:`depth.synthetic.camera.CameraModel`, its tuned and held-out sets); ``lightfield`` the
#: generator's own lights with its default camera; ``heldout`` the CGAN renderer's held-out variant
#: (:func:`depth.synthetic.skin_images.render_lightfield`), which no parameter was chosen on.
RENDERERS: dict[str, tuple[str, ...]] = {
    "cases-tuned": ("diffuse", "grazing", "flash", "falloff"),
    "cases-held-out": ("diffuse", "grazing", "flash", "falloff"),
    "lightfield": tuple(LIGHTS),
    "heldout": ("diffuse", "directional", "grazing", "flash"),
}
DEFAULT_RENDERER = "cases-tuned"


def render_scene(renderer: str, size: int, seed: int, light: str) -> LightField:
    """The (seed, light) scene of ``renderer`` (:data:`RENDERERS`), 9x9 views of ``size`` px."""
    if renderer not in RENDERERS:
        raise ValueError(f"renderer must be one of {sorted(RENDERERS)}, got {renderer!r}")
    if light not in RENDERERS[renderer]:
        raise ValueError(f"light {light!r} is not one of renderer {renderer}'s {RENDERERS[renderer]}")
    if renderer.startswith("cases-"):
        from depth.bench.cases import make_scene

        return make_scene(renderer.removeprefix("cases-").replace("-", "_"), seed, "vignetted", light, size)
    if renderer == "lightfield":
        return synthesize_lightfield(SynthConfig(shape=(size, size), seed=seed, **LIGHTINGS[light]))
    from depth.synthetic.skin_images import render_lightfield

    return render_lightfield(seed, (size, size), kind=light, variant="heldout")


def _with_weights(overrides: dict[str, Any], weights: str | None) -> dict[str, Any]:
    """``overrides`` with the generator file ``weights`` passed to every CGAN-based method."""
    if weights is None:
        return overrides
    out = dict(overrides)
    for key in ("normalise", "guide"):
        if out.get(key) in ("cgan", "fusion", "cgan_shared"):
            out[f"{key}_options"] = {**out.get(f"{key}_options", {}), "weights": weights}
    return out


def _shared_on_pairs(weights: str | None) -> Any:
    """A stack of N images then their N shifted copies -> each pair through ``cgan_shared`` with the
    unshifted image's correction applied to both (what two views of a light field receive)."""
    from depth.illumination.normalise import normalise_views

    options = {} if weights is None else {"weights": weights}

    def method(stack: np.ndarray) -> np.ndarray:
        n = len(stack) // 2
        out = np.empty_like(stack)
        for i in range(n):
            out[i], out[n + i] = normalise_views(np.stack([stack[i], stack[n + i]]), "cgan_shared", centre=0, **options)
        return out

    return method


def run_benchmark(size: int = 160, seeds: Sequence[int] = (1, 2), variants: Sequence[str] = tuple(VARIANTS),
                  lights: Sequence[str] | None = None, progress: bool = True,
                  renderer: str = DEFAULT_RENDERER, weights: str | None = None) -> dict[str, Any]:
    """Every variant on every (seed, light) scene of ``renderer``; returns a JSON-ready dict.

    ``lights`` default to the renderer's; ``weights``: a generator file instead of the bundled one.
    """
    lights = tuple(lights or RENDERERS[renderer])
    from depth.illumination.normalise import normalise_views
    from depth.illumination.shift_transfer import shift_transfer

    rows = []
    scenes = [(seed, light) for seed in seeds for light in lights]
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(scenes) * len(variants), desc="depth with illumination variants", unit="run")
    centres = []
    for seed, light in scenes:
        lf = render_scene(renderer, size, seed, light)
        centres.append(lf.centre_view)
        for vid in variants:
            name, overrides = VARIANTS[vid]
            start = time.perf_counter()
            disparity, _, _ = estimate(lf, DepthConfig(**_with_weights(overrides, weights)), track_memory=False)
            rows.append({"light": light, "seed": seed, "variant": name, **disparity_metrics(disparity, lf.ground_truth),
                         "time_s": time.perf_counter() - start})
            if bar is not None:
                bar.update(1)
                bar.set_postfix_str(f"{light} seed {seed} {name}")
    if bar is not None:
        bar.close()
    summary = {light: {name: {k: float(np.mean([r[k] for r in rows if r["light"] == light and r["variant"] == name]))
                              for k in (*_METRICS, "time_s")} for name in (VARIANTS[v][0] for v in variants)}
               for light in lights}
    views = np.stack(centres)
    options = {} if weights is None else {"weights": weights}
    transfer = None
    if size >= 48:  # the estimate leaves out a 16-px border
        transfer = {m: shift_transfer(lambda v, m=m: normalise_views(v, m, **(options if m != "identity" else {})), views)
                    for m in ("identity", "cgan", "fusion")}
    shared = any(VARIANTS[v][1].get("normalise") == "cgan_shared" for v in variants)
    if transfer is not None and shared:
        transfer["cgan_shared (pairs)"] = shift_transfer(_shared_on_pairs(weights), views)
    texture = texture_kept(views, ("cgan", "fusion", "cgan_shared") if shared else ("cgan", "fusion"), weights=weights)
    return {"size_px": size, "seeds": list(seeds), "renderer": renderer, "weights": weights,
            "lights": {k: (LIGHTINGS[k] if renderer == "lightfield" else {"light": k}) for k in lights}, "rows": rows,
            "summary": summary, "texture_kept": texture,
            "shift_transfer_of_centre_views": transfer}


def texture_kept(views: np.ndarray, methods: Sequence[str] = ("cgan", "fusion"),
                 weights: str | None = None) -> dict[str, dict[str, float]]:
    """How much of the views' own texture a method keeps: per band, the RMS spectral amplitude of
    the output over the input's (grey, whole view), and the correlation of their detail layers
    (image minus a Gaussian blur of sigma 2 px).  Shift transfer says whether texture moves with a
    shift; this says whether it is still the view's texture."""
    from scipy import ndimage

    from depth.illumination.normalise import CENTRE_METHODS, normalise_views
    from depth.illumination.shift_transfer import BANDS, band_label

    grey_in = np.asarray(views, np.float64).mean(-1)
    rows, cols = grey_in.shape[1:]
    radius = np.hypot(np.fft.fftfreq(rows)[:, None], np.fft.fftfreq(cols)[None, :])
    spec_in = np.abs(np.fft.fft2(grey_in)) ** 2
    out = {}
    options = {} if weights is None else {"weights": weights}
    for m in methods:
        if m in CENTRE_METHODS:  # each view with its own correction (the views are of different scenes)
            out_views = np.concatenate([normalise_views(v[None], m, **options) for v in views])
        else:
            out_views = normalise_views(views, m, **options)
        grey = out_views.astype(np.float64).mean(-1)
        spec = np.abs(np.fft.fft2(grey)) ** 2
        entry = {f"amplitude {band_label(b)}": float(np.sqrt(spec[:, (radius >= b[0]) & (radius < b[1])].mean()
                                                             / spec_in[:, (radius >= b[0]) & (radius < b[1])].mean()))
                 for b in BANDS}
        d_in = grey_in - ndimage.gaussian_filter(grey_in, (0, 2, 2))
        d_out = grey - ndimage.gaussian_filter(grey, (0, 2, 2))
        entry["detail correlation"] = float(np.mean([np.corrcoef(a.ravel(), b.ravel())[0, 1] for a, b in zip(d_in, d_out)]))
        out[m] = entry
    return out


def to_markdown(report: dict[str, Any]) -> str:
    """Per light, every variant's errors and its ratio to the matching alone; the shift transfer."""
    from depth.report import markdown_table

    renderer = report.get("renderer", "lightfield")
    source = {"lightfield": "depth.synthetic.lightfield (SynthConfig overrides: " + str(report['lights']) + ")",
              "heldout": "the CGAN renderer's held-out variant (depth.synthetic.skin_images.render_lightfield, "
                         "variant heldout, light kind forced per scene; no parameter was chosen on it)",
              }.get(renderer, f"issue 10's paired-lighting benchmark, set {renderer.removeprefix('cases-')} "
                              "(depth.bench.cases.make_scene, camera 'vignetted')")
    if report.get("weights"):
        source += f", generator {report['weights']}"
    lines = [f"Scenes of {source}: 9x9 views of {report['size_px']} px, seeds {report['seeds']}, lights "
             f"{list(report['lights'])}, camera depth.synthetic.camera.CameraModel; metrics of depth.estimation.metrics, means over seeds; ratio = MSE of the variant / "
             "MSE of the matching alone (the issue's bar: <= 1.05 under diffuse light, no worse under the others).", ""]
    for light, table in report["summary"].items():
        ref = table.get("matching alone", next(iter(table.values())))["mse_x100"]
        lines += [f"## {light} light", ""]
        lines.append(markdown_table(
            ["variant", "MSE×100", "ratio", "BadPix(0.07)", "BadPix(0.03)", "wrinkle fidelity", "wall s"],
            [[name, m["mse_x100"], m["mse_x100"] / ref if ref > 0 else float("nan"), m["badpix_007"], m["badpix_003"],
              m["wrinkle_fidelity"], m["time_s"]] for name, m in table.items()], digits=3))
    st = report["shift_transfer_of_centre_views"]
    if st:
        bands = list(next(iter(st.values())))
        lines += ["## Band shift transfer on the scenes' centre views (half-pixel shift)", ""]
        lines.append(markdown_table(["method"] + bands, [[m] + [v[b] for b in bands] for m, v in st.items()],
                                    digits=2))
    if report.get("texture_kept"):
        tk = report["texture_kept"]
        cols = list(next(iter(tk.values())))
        lines += ["", "## How much of the views' own texture survives (centre views of the scenes)", "",
                  "Output / input RMS spectral amplitude per band (cycles/px) and the correlation of the detail "
                  "layers (sigma 2 px) of output and input.", ""]
        lines.append(markdown_table(["method"] + cols, [[m] + [v[c] for c in cols] for m, v in tk.items()], digits=2))
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    from depth.report import add_report_option, command_line, publish_report

    parser = argparse.ArgumentParser(prog="python -m depth.bench.normalise", description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=160, help="view size in px (depth benchmark: 160)")
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2], help="scene seeds (depth benchmark: 1 2)")
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    parser.add_argument("--lights", nargs="+", default=None, choices=sorted({k for v in RENDERERS.values() for k in v}),
                        help="lights (default: all of the renderer's)")
    parser.add_argument("--renderer", default=DEFAULT_RENDERER, choices=list(RENDERERS),
                        help="scenes: issue 10's paired-lighting benchmark (tuned / held-out set), the light-field "
                             "generator's own lights, or the CGAN renderer's held-out variant")
    parser.add_argument("--weights", default=None, help="generator file (default: the bundled one)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--texture-only", action="store_true",
                        help="only measure how much of the centre views' texture the CGAN and the fusion keep")
    add_report_option(parser, "bench_normalise.md", "--out")
    args = parser.parse_args(argv)
    import torch

    torch.set_num_threads(args.threads)
    if args.texture_only:
        lights = args.lights or RENDERERS[args.renderer]
        views = np.stack([render_scene(args.renderer, args.size, seed, light).centre_view
                          for seed in args.seeds for light in lights])
        report = {"size_px": args.size, "seeds": list(args.seeds), "renderer": args.renderer, "lights": list(lights),
                  "texture_kept": texture_kept(views, weights=args.weights)}
        tk = report["texture_kept"]
        cols = list(next(iter(tk.values())))
        from depth.report import markdown_table

        body = (f"Centre views of the depth benchmark's scenes ({args.size} px, seeds {list(args.seeds)}, lights "
                f"{list(lights)}, renderer {args.renderer}): output / input RMS spectral amplitude per band (cycles/px) and the correlation "
                "of the detail layers (sigma 2 px) of output and input.\n\n"
                + markdown_table(["method"] + cols, [[m] + [v[c] for c in cols] for m, v in tk.items()], digits=2))
        publish_report(args.report, "How much of the light-field views' texture the CGAN keeps", body, report,
                       command=command_line("python -m depth.bench.normalise", argv))
        return 0
    report = run_benchmark(args.size, args.seeds, args.variants, args.lights, renderer=args.renderer,
                           weights=args.weights)
    publish_report(args.report, "Illumination normalisation in the depth pipeline", to_markdown(report), report,
                   command=command_line("python -m depth.bench.normalise", argv))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

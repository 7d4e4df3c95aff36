"""Light field -> disparity -> heightfield: the only module that knows the order of the stages.

``estimate(lightfield, config)`` runs (Sec. 3.4 of Ko et al. 2018, base method Jeon et al. 2015):

=============  ===============================================================================
normalise      illumination seam, ``depth.illumination.normalise.normalise_lightfield(lf, config.normalise)``
coarse         gain-invariant coarse sweep: label range (when nothing gives one) and a smooth map
photometric    flat-fielding of every view against the centre (parallax-aware), noise σ -> τ1/τ2,
               per-sample weights (saturated, black, specular), bad views left out with a warning
guide          optional: the guide image of the cost-slice filter and the texture mask, ``config.guide``
               (e.g. ``"cgan"``, the paper's CGAN output) applied to the input's centre view
               (default None: the matched centre view); after ``normalise="cgan_shared"`` the
               normalise stage hands it the generator's output of that view (no second pass)
value          HSV V channel of every view, bilateral-filtered (input of Eq. 9)
cost           C_μ1 (Eq. 6) and C_μ2 (Eq. 9) with the phase shift of Eq. 5, then C_μ (Eq. 11)
zncc           a ZNCC term mixed into C_μ (``zncc_weight``; ``depth.estimation.zncc``)
filter         guided filtering of each cost slice, reference view as guide
confidence     WTA labels d_a and the inlier set ζ
shadow         optional: soft mask of dark pixels without texture above the noise (cast shadows)
graph_cut      α-expansion on Eq. 12
wmf            weighted median filter (only the Jeon-style baseline)
subpixel       parabola fit around each label
hole_fill      guided enhancement + Bradley threshold -> texture mask, hole filling (Sec. 3.4.2)
shadow_fill    optional: shadowed pixels take a plane through their confident neighbours
curvature      optional field-curvature correction (Eq. 4, ``depth.lightfield.calibrate``)
uncertainty    each cell's 1σ from cost curvature, peak ratio and agreement of two view halves
heightfield    disparity (px) -> height (m), with ``z_std_m``
=============  ===============================================================================

Every parameter is a field of :class:`DepthConfig` with its default and where it comes from.
"""

from __future__ import annotations

import functools
import math
import os
import time
import tracemalloc
import warnings
from dataclasses import asdict, dataclass, field, fields
from typing import Any, Callable

import numpy as np

from depth.estimation.channels import channel_max
from depth.estimation.cost import build_cost_volumes, combine_costs, cost_volume_bytes, label_disparities, value_channel
from depth.estimation.cost_batched import (BATCHED_SHIFTS, COMPUTE_CHOICES, ComputeError, accumulator_count,
                                           build_cost_volumes_batched, plan_batches, resolve_device)
from depth.estimation.heightfield import Heightfield
from depth.estimation.guided import GuidedFilter
from depth.lightfield.model import LightField
from depth.lightfield.strips import run_strips
from depth.illumination.normalise import METHODS as NORMALISE_METHODS
from depth.illumination.normalise import (CENTRE_METHODS, GENERATOR_METHODS, PASS_METHODS,
                                          normalise_lightfield_with_centre_pass, normalise_views)
from depth.estimation.optimize import (confident_labels, eq12_energy, filter_cost_volume, graph_cut, subpixel_refine,
                            weighted_median_filter)
from depth.estimation.refine import HOLE_FILL_MODES, hole_fill, texture_mask
from depth.estimation.coarse import coarse_sweep
from depth.estimation.photometric import (FLAT_FIELD_MODES, QUANTISATION_SIGMA, SATURATION_LEVEL, bad_views, flat_field, noise_sigma,
                                         sample_weights, saturation_weights, view_noise_weights)
from depth.estimation.uncertainty import disparity_std, load_calibration
from depth.lightfield.lytro_optics import LYTRO_SPACING_M, lytro_depth_per_disparity_m

__all__ = ["DepthConfig", "DepthError", "DepthWarning", "estimate", "estimated_peak_bytes", "PRESETS", "preset",
           "disparity_range", "label_count",
           "DEFAULT_N_LABELS",
           "disparity_to_height", "DEFAULT_DISPARITY_RANGE", "DEFAULT_SPACING_M",
           "DEFAULT_DEPTH_PER_DISPARITY_M", "STAGES"]

#: Disparity range (px) for Lytro-class light fields without metadata (Jeon et al.: about ±1 px).
DEFAULT_DISPARITY_RANGE = (-1.0, 1.0)
#: Object-side pixel size assumed when the metadata has none (m): a first-generation Lytro at
#: macro distance over a finger (:mod:`depth.lightfield.lytro_optics`).
DEFAULT_SPACING_M = LYTRO_SPACING_M
#: Number of disparity labels (the paper's "d = 25").
DEFAULT_N_LABELS = 25
#: Height per pixel of disparity assumed when unknown (m): the same camera model
#: (``spacing / tan(1.4°)`` between neighbouring views, about 1.23 mm).
DEFAULT_DEPTH_PER_DISPARITY_M = lytro_depth_per_disparity_m()

STAGES = ("normalise", "coarse", "photometric", "guide", "value", "cost", "zncc", "filter", "confidence", "shadow",
          "graph_cut", "wmf", "subpixel", "hole_fill", "shadow_fill", "curvature", "uncertainty", "heightfield")


class DepthError(ValueError):
    """Input or configuration the depth pipeline cannot use; the message says which and why."""


class DepthWarning(UserWarning):
    """Input the pipeline could use only in part (e.g. views it left out); the message names them."""


@dataclass(frozen=True)
class DepthConfig:
    """Every parameter of :func:`estimate` (pixels, costs in intensity units of [0, 1] views).

    Defaults: the paper's where it states them (α_μ1 = 0.5, α_μ2 = 0.8, 25 labels, hole-filling
    window 2), Jeon et al.'s where it is silent (τ1 = τ2 = 0.5, guided filter r = 5, ε = 1e-4),
    and our own measured choices otherwise (marked "ours" - see ``assets/docs/depth.md``).
    """

    # illumination seam
    normalise: str = "identity"
    normalise_options: dict[str, Any] = field(default_factory=dict)
    # guide image of the cost-slice filter and the texture mask (Sec. 3.2: the paper's CGAN output);
    # None: the centre view that is matched (after ``normalise``); else a normalise method applied
    # to the input's centre view, so each use of a normaliser can be measured on its own (issue 11).
    # Ours, measured: "cgan" is better under grazing light (0.91x / 0.94x) but worse under diffuse light
    # (1.04x / 1.07x) and the tuned flash (1.02x) on issue 10's paired-lighting benchmark (three seeds
    # per set, reports/depth_guide/), so the matched centre view stays the default
    guide: str | None = None
    guide_options: dict[str, Any] = field(default_factory=dict)
    auto_exposure: bool = True  # ours: stretch dark data (e.g. 12-bit in uint16) to [0, 1]
    # labels (None: metadata disp_min/disp_max, else a coarse sweep of the data, else DEFAULT_DISPARITY_RANGE)
    disp_min: float | None = None
    disp_max: float | None = None
    n_labels: int | None = None  # None: metadata "n_labels", else DEFAULT_N_LABELS (paper: "d = 25") or more
    range_from_data: bool = True  # ours: coarse sweep when neither config nor metadata give a range
    sweep_min: float = -3.0  # searched by the coarse sweep, px
    sweep_max: float = 3.0
    max_label_step_px: float = 0.12  # ours: more than 25 labels when the range needs them
    range_min_pad_px: float = 0.16  # ours, measured: a swept range is padded by at least this (px) each side
    # photometric invariance across views (ours, depth.estimation.photometric)
    photometric: str = "poly"  # flat-field mode; "none" = the published costs as they are
    photometric_sigma_px: float = 8.0  # low-pass of the gain fields
    # ours, measured (assets/docs/depth.md, section 2): a quartic fitted twice takes vignetted views from
    # 1.21x / 1.425x to 1.07x / 1.20x the equal case; its errors under grazing and flash light are the
    # quadratic's (their ratios to diffuse light rise because the diffuse error falls); fitted on every
    # second sample (photometric.FIT_STRIDE) it costs about 0.15 s more than the quadratic once at 380²
    # (a development measurement, one thread: assets/docs/performance.md, fifth round)
    photometric_poly_degree: int | None = None  # total degree of the "poly" mode's log-gain polynomial (None: 4)
    photometric_passes: int | None = None  # the flat-field repeated on its own output (None: 2; 1: once)
    sample_weights: bool = False  # saturated / black samples excluded per pixel and view (measured: off)
    specular_weights: bool = True  # and view-dependent highlights down-weighted
    exclude_bad_views: bool = True  # unusable views left out with a DepthWarning
    tau_from_noise: bool = True  # τ1, τ2 from the light field's noise σ (else tau1 / tau2 as given)
    noise_weights: bool = False  # each view weighted by (σ_centre / σ_view)² after flat-fielding (measured: off)
    # cast shadows (depth.estimation.texture_confidence): a soft mask of pixels that are dark (below
    # shadow_dark_level of the centre view's median) and without texture above the shadow's noise;
    # shadow_fill: their disparity from a plane through the confident neighbours (after hole filling);
    # shadow_graph_cut: their cost curves also scaled by the mask's weight for Eq. 12
    shadow_fill: bool = True  # measured on the tuned set: assets/docs/depth.md, robust costs
    shadow_graph_cut: bool = False
    shadow_dark_level: float = 0.25
    tau_noise_factor: float = 16.0  # τ1 = factor x sqrt(2) σ, capped at tau1 (ours, measured)
    # cost volumes (Eq. 5-11)
    cost: str = "mu"  # "mu" (Eq. 11), "mu1" (Eq. 6 only), "jeon" (SAD + |∇| difference)
    shift_method: str = "auto"  # ours, measured: Eq. 5's "phase" shift, "cubic" where the views clip (it rings there)
    auto_cubic_saturated_share: float = 0.001  # "auto": cubic when more samples than this are saturated
    tau1: float = 0.5  # Jeon et al.
    tau2: float = 0.5  # Jeon et al.
    window_radius: int = 0  # W_l half-width; 0 = per pixel, the guided filter aggregates (ours)
    alpha_mu1: float = 0.5  # paper
    alpha_mu2: float = 0.8  # paper
    alpha_mu: float = 0.5  # ours (the paper gives none)
    zncc_weight: float = 0.85  # ours, measured: share of a ZNCC term in C_μ (depth.estimation.zncc)
    zncc_radius: int = 2  # its window half-width (px)
    zncc_sample_weights: bool = False  # the per-sample weights (sample_weights) weigh the ZNCC term too
    zncc_view_step: int = 2  # ours, measured: ZNCC over the views whose offsets are multiples of this (1: all)
    zncc_min_views: int = 16  # ... unless that leaves fewer views than this: then all of them
    zncc_min_size_px: int = 96  # ours, measured: no ZNCC term on smaller views (worse at 39-80 px)
    # centre-free cost of opposite view pairs (depth.estimation.specular_pairs), for light that clips (the flash):
    # its share in the matched volume everywhere / at saturated centre pixels (0, 0: off, the default)
    pair_weight: float = 0.0
    pair_saturated_weight: float = 0.0
    pair_only_when_clipped: bool = True  # only where the views clip (the "auto" shift's cubic rule), else always
    pair_view_step: int = 2  # pairs among the views whose offsets are multiples of this (1: all 40 pairs of 9x9)
    bilateral_diameter: int = 5  # ours
    bilateral_sigma_colour: float = 0.1  # ours
    bilateral_sigma_space: float = 2.0  # ours
    view_radius: int | None = None  # use views with max(|du|,|dv|) <= this (None: all)
    use_validity: bool = True  # weight each view by LightField.validity when the file has it
    threads: int | None = None  # threads over the views in the cost stage (None: all cores)
    compute: str = "auto"  # cost stage on "cuda" / "cpu" (torch, batched); "auto": CUDA when torch sees a GPU
    cost_backend: str = "torch"  # "torch" (batched, depth.estimation.cost_batched) or "opencv" (the reference)
    cost_batch_bytes: int = 256 * 1024**2  # peak memory of the batched cost stage (sets its block size)
    # cost-slice filtering
    cost_filter: bool = True
    filter_radius: int = 2  # ours, measured (Jeon et al.: 5, which flattens skin relief)
    filter_eps: float = 1e-4  # Jeon et al.
    # Eq. 12
    graph_cut: bool = True
    confidence_quantile: float = 0.5  # ours: ζ = the more confident half
    lambda1: float = 0.0005  # ours, cost units per label
    lambda2: float = 0.0005  # ours, cost units per label
    smooth_truncation: float | None = None  # paper: plain |d - d'|
    # ours, measured (issue 15): one α-expansion sweep, warm-started from the WTA labels; on the
    # Lytro-sized benchmark (seeds 11 and 23) a second sweep changed no label and cost 0.8 s
    gc_cycles: int = 1
    # Jeon-style weighted median filter (baseline only)
    weighted_median: bool = False
    wmf_radius: int = 7
    wmf_eps: float = 1e-3
    # sub-label refinement
    subpixel: bool = True
    # ours, measured (assets/docs/depth.md, "Detail"): the cut's labels are refined on C_μ with a smaller
    # share of the ZNCC term than the cut saw (its 5x5 windows flatten the relief): this share (0: C_μ
    # alone; None: the matched volume, zncc_weight), each label first moved to that volume's lowest cost
    # within ±subpixel_search_labels labels; only where at most subpixel_max_saturated_share of the samples
    # clip (a flash's sheen, grazing highlights: there C_μ without the ZNCC term is misled, the matched volume)
    subpixel_zncc_weight: float | None = 0.3
    # the C_μ of that refinement: "c_mu" (Eq. 6-11 as the matching uses it), "luminance" (Eq. 7's RGB SAD
    # replaced by the grey image's difference: a lenslet decoder's per-view demosaicing is mostly colour) or
    # "auto": luminance for views decoded from a lenslet image (they carry a validity map, which is how auto
    # tells them: any light field with a validity map counts as decoded), else c_mu.
    # Ours, measured (assets/docs/depth.md, section 11): on lenslet-decoded views luminance lowers MSE by 8 % /
    # 7 % (tuned / held out); on views without demosaicing it costs 2-4 %, hence "auto"
    subpixel_detail_cost: str = "auto"
    subpixel_search_labels: int = 1
    subpixel_max_saturated_share: float = 0.001
    subpixel_clipped_search_labels: int = 0  # where the detail refinement is off (views clip): search ± this on the matched volume
    # Sec. 3.4.2
    hole_filling: bool = True
    enhance_radius: int = 4
    enhance_eps: float = 1e-2
    enhance_boost: float = 3.0
    bradley_window: int | None = None  # None: width / 8 (Bradley & Roth)
    bradley_t: float = 0.15  # Bradley & Roth
    hole_window: int = 2  # paper: "window size = 2" (half-width, see depth.estimation.refine)
    hole_fill_mode: str = "symmetric"  # ours, measured; "raise" (the paper as read), "confidence"
    # uncertainty (z_std_m)
    uncertainty: bool = True
    # heightfield
    spacing_m: float | None = None  # None: metadata spacing_m, else DEFAULT_SPACING_M
    depth_per_disparity_m: float | None = None  # None: metadata, else DEFAULT_DEPTH_PER_DISPARITY_M
    curvature_calibration: str | None = None  # path of a depth.lightfield.calibrate result, applied to disparity
    # limits
    max_memory_bytes: int = 4 * 1024**3

    def __post_init__(self) -> None:
        self._check_number_types()
        for name in ("normalise", "guide"):
            value = getattr(self, name)
            if value is not None and value not in NORMALISE_METHODS:
                raise DepthError(f"DepthConfig.{name} must be one of {', '.join(sorted(NORMALISE_METHODS))}"
                                 f"{' or None' if name == 'guide' else ''}, got {value!r}")
        if self.cost not in ("mu", "mu1", "jeon"):
            raise DepthError(f"DepthConfig.cost must be 'mu', 'mu1' or 'jeon', got {self.cost!r}")
        if self.n_labels is not None and self.n_labels < 3:
            raise DepthError(f"DepthConfig.n_labels must be at least 3, got {self.n_labels}")
        if (self.disp_min is None) != (self.disp_max is None):
            raise DepthError("DepthConfig.disp_min and disp_max must be given together")
        if self.disp_min is not None and not self.disp_max > self.disp_min:
            raise DepthError(f"disparity range [{self.disp_min}, {self.disp_max}] is empty")
        for name in ("tau1", "tau2", "filter_eps", "enhance_eps", "wmf_eps"):
            if not getattr(self, name) > 0:
                raise DepthError(f"DepthConfig.{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("alpha_mu1", "alpha_mu2", "alpha_mu", "zncc_weight", "pair_weight", "pair_saturated_weight"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise DepthError(f"DepthConfig.{name} must lie in [0, 1], got {getattr(self, name)!r}")
        if self.threads is not None and int(self.threads) < 1:
            raise DepthError(f"DepthConfig.threads must be >= 1 or None, got {self.threads!r}")
        for name in ("filter_radius", "hole_window", "gc_cycles", "enhance_radius", "wmf_radius", "zncc_radius",
                     "zncc_view_step", "zncc_min_views", "pair_view_step"):
            if int(getattr(self, name)) < 1:
                raise DepthError(f"DepthConfig.{name} must be >= 1, got {getattr(self, name)!r}")
        if int(self.zncc_min_size_px) < 0:
            raise DepthError(f"DepthConfig.zncc_min_size_px must be >= 0, got {self.zncc_min_size_px!r}")
        if self.view_radius is not None and self.view_radius < 1:
            raise DepthError(f"DepthConfig.view_radius must be >= 1 or None, got {self.view_radius!r}")
        if self.window_radius < 0:
            raise DepthError(f"DepthConfig.window_radius must be >= 0, got {self.window_radius!r}")
        if self.compute not in COMPUTE_CHOICES:
            raise DepthError(f"DepthConfig.compute must be one of {', '.join(COMPUTE_CHOICES)}, got {self.compute!r}")
        if self.cost_backend not in ("torch", "opencv"):
            raise DepthError(f"DepthConfig.cost_backend must be 'torch' or 'opencv', got {self.cost_backend!r}")
        if not self.cost_batch_bytes >= 16 * 1024**2:
            raise DepthError(f"DepthConfig.cost_batch_bytes must be at least 16 MiB, got {self.cost_batch_bytes!r}")
        if self.shift_method not in ("auto", "phase", "sinc", "cubic", "linear"):
            raise DepthError(f"DepthConfig.shift_method must be auto, phase, sinc, cubic or linear, "
                             f"got {self.shift_method!r}")
        for name in ("spacing_m", "depth_per_disparity_m"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value > 0):
                raise DepthError(f"DepthConfig.{name} must be a positive length in metres, got {value!r}")
        for name in ("lambda1", "lambda2"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise DepthError(f"DepthConfig.{name} must be a finite number >= 0, got {getattr(self, name)!r}")
        for name in ("confidence_quantile", "bradley_t", "auto_cubic_saturated_share", "subpixel_max_saturated_share"):
            if not 0.0 <= getattr(self, name) < 1.0:
                raise DepthError(f"DepthConfig.{name} must lie in [0, 1), got {getattr(self, name)!r}")
        if self.smooth_truncation is not None and not self.smooth_truncation > 0:
            raise DepthError(f"DepthConfig.smooth_truncation must be > 0 or None, got {self.smooth_truncation!r}")
        if not 0.0 < self.shadow_dark_level < 1.0:
            raise DepthError(f"DepthConfig.shadow_dark_level must lie in (0, 1), got {self.shadow_dark_level!r}")
        if self.photometric not in FLAT_FIELD_MODES:
            raise DepthError(f"DepthConfig.photometric must be one of {FLAT_FIELD_MODES}, got {self.photometric!r}")
        if self.photometric_passes is not None and self.photometric_passes < 1:
            raise DepthError(f"DepthConfig.photometric_passes must be >= 1, got {self.photometric_passes!r}")
        if self.photometric_poly_degree is not None and not 1 <= self.photometric_poly_degree <= 6:
            raise DepthError(f"DepthConfig.photometric_poly_degree must lie in 1..6, got {self.photometric_poly_degree!r}")
        if self.photometric != "poly" and self.photometric_poly_degree is not None:
            raise DepthError(f"DepthConfig.photometric_poly_degree applies to photometric='poly' only, "
                             f"not {self.photometric!r}")
        if self.photometric == "none" and self.photometric_passes is not None:
            raise DepthError("DepthConfig.photometric_passes needs a flat-field, but photometric is 'none'")
        if self.subpixel_zncc_weight is not None and not 0.0 <= self.subpixel_zncc_weight <= 1.0:
            raise DepthError(f"DepthConfig.subpixel_zncc_weight must lie in [0, 1] or be None, "
                             f"got {self.subpixel_zncc_weight!r}")
        if self.subpixel_detail_cost not in SUBPIXEL_DETAIL_COSTS:
            raise DepthError(f"DepthConfig.subpixel_detail_cost must be one of {SUBPIXEL_DETAIL_COSTS}, "
                             f"got {self.subpixel_detail_cost!r}")
        for name in ("subpixel_search_labels", "subpixel_clipped_search_labels"):
            if getattr(self, name) < 0:
                raise DepthError(f"DepthConfig.{name} must be >= 0, got {getattr(self, name)!r}")
        if self.hole_fill_mode not in HOLE_FILL_MODES:
            raise DepthError(f"DepthConfig.hole_fill_mode must be one of {HOLE_FILL_MODES}, got {self.hole_fill_mode!r}")
        if not self.sweep_max > self.sweep_min:
            raise DepthError(f"coarse sweep range [{self.sweep_min}, {self.sweep_max}] is empty")
        for name in ("max_label_step_px", "tau_noise_factor", "photometric_sigma_px", "range_min_pad_px"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise DepthError(f"DepthConfig.{name} must be > 0, got {getattr(self, name)!r}")


    #: Numeric fields that may also be None (their defaults are None).
    _OPTIONAL_NUMBERS = ("disp_min", "disp_max", "n_labels", "smooth_truncation", "subpixel_zncc_weight",
                         "spacing_m", "depth_per_disparity_m", "bradley_window", "view_radius", "threads",
                         "photometric_poly_degree", "photometric_passes")

    def _check_number_types(self) -> None:
        """Every numeric field holds a real number (an integer where its default is one): a string or
        None where a number belongs is a one-line :class:`DepthError` naming the field, not a
        comparison's TypeError deep inside a check."""
        for spec in fields(self):
            default = spec.default
            value = getattr(self, spec.name)
            optional = spec.name in self._OPTIONAL_NUMBERS
            if optional and value is None:
                continue
            if isinstance(default, bool) or not (optional or isinstance(default, (int, float))):
                continue
            integral = isinstance(default, int) or spec.name in ("n_labels", "bradley_window", "view_radius", "threads",
                                                                 "photometric_poly_degree", "photometric_passes")
            if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
                kind = "an integer" if integral else "a number"
                raise DepthError(f"DepthConfig.{spec.name} must be {kind}{' or None' if optional else ''}, "
                                 f"got {value!r}")
            if integral and float(value) != int(value):
                raise DepthError(f"DepthConfig.{spec.name} must be an integer, got {value!r}")
            if integral and not isinstance(value, int):  # 2.0 -> 2: counts reach range() and array shapes
                object.__setattr__(self, spec.name, int(value))

#: The published costs as they are: the matched centre view as the guide (no CGAN), Eq. 5's phase shift, no
#: flat-fielding, no sample weights, Jeon et al.'s τ, no shadow fill, no ZNCC term (and round 1's padding of a swept range, so the baselines stay as they were measured).
PUBLISHED_COSTS: dict[str, Any] = {"guide": None, "photometric": "none", "sample_weights": False, "tau_from_noise": False,
                                   "shadow_fill": False,
                                   "noise_weights": False, "shift_method": "phase", "zncc_weight": 0.0,
                                   "range_min_pad_px": 0.08}  # the baselines' swept range as before round 2

#: Configurations compared by ``depth.bench.accuracy``: the paper's pipeline, a faster variant of it
#: (the inner 5x5 views), WTA on C_μ1, the Jeon-et-al.-style baseline (the last
#: two in their published form; pass ``photometric="poly"`` etc. for the invariance), and the
#: plain WTA reference of issue 10 (mean over views of SAD + gradient cost, 7x7 box, WTA over
#: 33 labels in -1...1 px, parabola sub-label; nothing else: no view is checked or left out).
PRESETS: dict[str, dict[str, Any]] = {
    "paper": {},
    "wta_mu1": {"cost": "mu1", "cost_filter": False, "graph_cut": False, "subpixel": False,
                "hole_filling": False, **PUBLISHED_COSTS},
    # measured: bilinear shifts lock onto whole pixels; the former sub-label refinement (on 5x5 views the detail
    # refinement's MSE went both ways on the tuned cases, +-10 %, assets/docs/depth.md "Detail")
    "fast": {"view_radius": 2, "subpixel_zncc_weight": None, "subpixel_search_labels": 0},
    "jeon": {"cost": "jeon", "n_labels": 100, "alpha_mu1": 0.5, "filter_radius": 5, "graph_cut": True,
             "lambda1": 1e-4, "lambda2": 1e-4,  # best of a sweep 1e-4..5e-3 for this cost
             "smooth_truncation": 4.0, "weighted_median": True, "hole_filling": False, **PUBLISHED_COSTS},
    "plain_wta": {"cost": "jeon", "alpha_mu1": 0.5, "disp_min": -1.0, "disp_max": 1.0, "n_labels": 33,
                  "window_radius": 3, "cost_filter": False, "graph_cut": False, "subpixel": True,
                  "hole_filling": False, "use_validity": False, "exclude_bad_views": False,
                  **{**PUBLISHED_COSTS, "shift_method": "cubic"}},
}


def preset(name: str, **overrides: Any) -> DepthConfig:
    """A :class:`DepthConfig` for one of :data:`PRESETS`, with ``overrides``."""
    if name not in PRESETS:
        raise DepthError(f"unknown depth preset {name!r}; known: {', '.join(PRESETS)}")
    return DepthConfig(**{**PRESETS[name], **overrides})


def given_disparity_range(lf: LightField, config: DepthConfig) -> tuple[float, float] | None:
    """(min, max) disparity in px given by the config, else by the metadata, else None."""
    if config.disp_min is not None:
        return float(config.disp_min), float(config.disp_max)
    meta = lf.metadata
    if "disp_min" in meta and "disp_max" in meta:
        lo, hi = float(meta["disp_min"]), float(meta["disp_max"])
        if not hi > lo:
            raise DepthError(f"metadata disparity range [{lo}, {hi}] is empty")
        return lo, hi
    return None


def disparity_range(lf: LightField, config: DepthConfig) -> tuple[float, float]:
    """(min, max) disparity in px: the config's, else the metadata's, else the Lytro default
    (the pipeline itself sweeps the data instead of taking the default, see ``range_from_data``)."""
    return given_disparity_range(lf, config) or DEFAULT_DISPARITY_RANGE


def label_count(lf: LightField, config: DepthConfig) -> int:
    """Labels: the config's, else the metadata's ``n_labels``, else :data:`DEFAULT_N_LABELS`."""
    if config.n_labels is not None:
        return int(config.n_labels)
    value = lf.metadata.get("n_labels")
    if value is None:
        return DEFAULT_N_LABELS
    try:
        count = int(value)
    except (TypeError, ValueError) as exc:
        raise DepthError(f"metadata n_labels must be an integer, got {value!r}") from exc
    if count < 3:
        raise DepthError(f"metadata n_labels must be at least 3, got {count}")
    return count


def _spacing(lf: LightField, config: DepthConfig) -> tuple[float, float]:
    if config.spacing_m is not None:
        return float(config.spacing_m), float(config.spacing_m)
    value = lf.metadata.get("spacing_m")
    if value is None:
        return DEFAULT_SPACING_M, DEFAULT_SPACING_M
    values = np.atleast_1d(np.asarray(value, dtype=np.float64)).ravel()
    dy, dx = (values[0], values[0]) if values.size == 1 else (values[0], values[1])
    return float(dy), float(dx)


def disparity_to_height(disparity: np.ndarray, depth_per_disparity_m: float) -> np.ndarray:
    """Heights (m, float32) from disparity (px): ``(d - min d) · depth_per_disparity_m``.

    Larger disparity is nearer the camera (HCI convention), so it is higher skin; the lowest
    point of the patch is at z = 0.
    """
    d = np.asarray(disparity, dtype=np.float64)
    return ((d - d.min()) * depth_per_disparity_m).astype(np.float32)


class _StageTimer:
    """Times each stage (wall ``time_s`` and process CPU ``cpu_s``, all threads) and records its
    peak traced memory (tracemalloc) in ``diagnostics``."""

    def __init__(self, diagnostics: dict[str, Any], progress: Callable[[str, float], None] | None,
                 track_memory: bool) -> None:
        self.stages: dict[str, dict[str, float]] = {}
        diagnostics["stages"] = self.stages
        self.progress = progress
        self.track_memory = track_memory
        self._started_tracing = False
        if track_memory and not tracemalloc.is_tracing():
            tracemalloc.start()
            self._started_tracing = True

    def run(self, name: str, func: Callable[[], Any]) -> Any:
        if self.progress is not None:
            self.progress(name, 0.0)
        base = 0
        if self.track_memory:
            tracemalloc.reset_peak()
            base = tracemalloc.get_traced_memory()[0]
        start, cpu_start = time.perf_counter(), time.process_time()
        result = func()
        elapsed = time.perf_counter() - start
        entry = {"time_s": elapsed, "cpu_s": time.process_time() - cpu_start}
        if self.track_memory:
            current, peak = tracemalloc.get_traced_memory()
            entry["peak_mib"] = (peak - base) / 2**20
            entry["held_mib"] = current / 2**20
        self.stages[name] = entry
        if self.progress is not None:
            self.progress(name, 1.0)
        return result

    def close(self) -> None:
        if self._started_tracing:
            tracemalloc.stop()


#: The C_μ of the detail-keeping sub-label refinement (``DepthConfig.subpixel_detail_cost``).
SUBPIXEL_DETAIL_COSTS = ("auto", "c_mu", "luminance")
#: The flat-field's defaults where the configuration leaves them None (DepthConfig's comments say why).
DEFAULT_POLY_DEGREE = 4
DEFAULT_FLAT_FIELD_PASSES = 2


def flat_field_options(config: DepthConfig) -> dict[str, int]:
    """``poly_degree`` and ``passes`` of :func:`depth.estimation.photometric.flat_field` for ``config``
    (its values, or :data:`DEFAULT_POLY_DEGREE` and, for the ``"poly"`` mode,
    :data:`DEFAULT_FLAT_FIELD_PASSES` where None; the other modes run once unless asked)."""
    degree = config.photometric_poly_degree
    passes = config.photometric_passes
    if passes is None:  # the second pass was measured for the polynomial; the other modes run once
        passes = DEFAULT_FLAT_FIELD_PASSES if config.photometric == "poly" else 1
    return {"poly_degree": DEFAULT_POLY_DEGREE if degree is None else int(degree), "passes": int(passes)}


def _threads(config: DepthConfig) -> int:
    """Cost-stage threads: the config's, else every core."""
    return int(config.threads) if config.threads is not None else max(1, os.cpu_count() or 1)


def _uses_batched_cost(config: DepthConfig, shift_method: str | None = None) -> bool:
    """Whether the cost stage runs batched in torch (phase and cubic shifts; linear stays on
    OpenCV).  ``shift_method``: the one the run resolved ``"auto"`` to (default: the config's;
    ``"auto"`` counts as batched, both its choices are)."""
    method = shift_method or config.shift_method
    return config.cost_backend == "torch" and (method in BATCHED_SHIFTS or method == "auto")


def _cost_device(config: DepthConfig) -> str:
    try:
        return resolve_device(config.compute)
    except ComputeError as exc:
        raise DepthError(str(exc)) from None


def _detail_cost(config: DepthConfig, has_validity: bool) -> str:
    """``config.subpixel_detail_cost`` resolved for a light field (``"auto"``: luminance for views a
    lenslet decoder made, which carry a validity map; the batched cost stage computes it)."""
    if config.subpixel_detail_cost != "auto":
        return config.subpixel_detail_cost
    return "luminance" if has_validity and _uses_batched_cost(config) else "c_mu"


def _wants_luminance(config: DepthConfig, has_validity: bool, min_side_px: int) -> bool:
    """Whether the cost stage may also sum the grey image's C_μ1 for the sub-label refinement (the
    memory estimate's bound: the detail cost is luminance and the refinement may run on a C_μ share;
    the run itself also knows whether the views clip, :func:`_detail_share`)."""
    share = config.subpixel_zncc_weight  # the rules of _detail_share that need no light field
    return (_detail_cost(config, has_validity) == "luminance" and config.subpixel and share is not None
            and config.zncc_weight > 0 and not math.isclose(share, config.zncc_weight)
            and min_side_px >= config.zncc_min_size_px)


def _cost_stage_bytes(lf: LightField, config: DepthConfig, n_labels: int, device: str) -> int:
    """Peak bytes of the cost stage and the stages after it (estimate, before any allocation)."""
    u, v, h, w, _ = lf.views.shape
    later = cost_volume_bytes(n_labels, h, w, 1)
    if not _uses_batched_cost(config):
        return cost_volume_bytes(n_labels, h, w, _threads(config))
    disp_lo, disp_hi = disparity_range(lf, config)
    has_validity = bool(config.use_validity and lf.validity is not None)
    weighted = has_validity or bool(config.sample_weights)
    channels = (4 if config.cost == "mu" else 3) + int(has_validity)
    n_views = len(_view_offsets(lf, config.view_radius))
    max_shift = max(abs(disp_lo), abs(disp_hi)) * max(u // 2, v // 2, 1)
    try:
        luminance = _wants_luminance(config, lf.validity is not None, min(h, w))
        accumulators = accumulator_count(config.cost == "mu", weighted, bool(config.uncertainty), luminance)
        plan = plan_batches(n_labels, h, w, channels, max_shift, n_views, config.cost_batch_bytes, device,
                            accumulators)
    except ComputeError as exc:
        raise DepthError(f"{exc} (DepthConfig.cost_batch_bytes)") from None
    workers = 1 if device != "cpu" else max(1, min(_threads(config), n_views))
    # each CPU worker holds its own accumulators; the values (V) of every view (and the sample
    # weights) sit beside the views; C_μ1, C_μ2 and C_μ come back as numpy volumes
    per_view_planes = 1 + int(bool(config.sample_weights))
    zncc_volumes = 2 if config.zncc_weight > 0 and min(h, w) >= config.zncc_min_size_px else 0  # C_ZNCC, blend
    pair_volumes = 2 if (config.pair_weight > 0 or config.pair_saturated_weight > 0) else 0  # the pair cost, its blend
    stage = (workers * plan.peak_bytes + (3 + zncc_volumes + 2 * int(luminance) + pair_volumes) * 4 * n_labels * h * w
             + per_view_planes * u * v * h * w * 4)
    return max(stage, later)


#: Why ``subpixel_detail_cost="luminance"`` cannot run (the OpenCV cost path has no grey C_μ).
_LUMINANCE_NEEDS_BATCHED = ("DepthConfig.subpixel_detail_cost='luminance' needs the batched cost stage: "
                            "cost_backend 'torch' and shift_method phase, cubic, sinc or auto (not 'opencv' or 'linear')")


def _check_input(lf: LightField, config: DepthConfig, n_labels: int) -> None:
    u, v, h, w, _ = lf.views.shape
    if config.subpixel_detail_cost == "luminance" and not _uses_batched_cost(config):
        raise DepthError(_LUMINANCE_NEEDS_BATCHED)
    if u * v < 3:
        raise DepthError(f"depth needs at least 3 views (a centre and two others), got {u}x{v}")
    if h < 16 or w < 16:
        raise DepthError(f"views of {h}x{w} px are too small for depth estimation (at least 16x16)")
    need = _peak_bytes(lf, config, n_labels)
    if need > config.max_memory_bytes:
        raise DepthError(
            f"depth estimation of {h}x{w} px views with {n_labels} labels needs about "
            f"{need / 2**30:.1f} GiB (limit {config.max_memory_bytes / 2**30:.1f} GiB, "
            f"DepthConfig.max_memory_bytes); crop the views or use fewer labels")


def estimated_peak_bytes(lf: LightField, config: DepthConfig | None = None) -> int:
    """What :func:`estimate` expects to hold at its peak for ``lf`` (bytes), as checked before it starts:
    the larger of the cost stage (with the stages after it) and the CGAN generator's passes of a CGAN
    ``guide`` / ``normalise`` (:func:`depth.illumination.cgan.generator_peak_bytes`), plus the input
    and the normalised views."""
    config = config or DepthConfig()
    return _peak_bytes(lf, config, label_count(lf, config))


def _generator_config(options: dict[str, Any]) -> Any:
    """The architecture of the CGAN generator that ``options`` (``weights=``) name; the bundled
    architecture where the file cannot be read (the stage that loads it says why)."""
    from depth.illumination.cgan import CGANWeightsError, GeneratorConfig, cached_generator

    try:
        return cached_generator(options.get("weights")).config
    except CGANWeightsError:
        return GeneratorConfig()


def _generator_stage_bytes(lf: LightField, config: DepthConfig) -> int:
    """Peak bytes of the CGAN generator's passes beyond the views (estimate): its activations on the
    centre view (``guide``, ``normalise="cgan_shared"``) or on a batch of views (``normalise`` "cgan",
    "fusion"), :func:`depth.illumination.cgan.generator_peak_bytes`; 0 without the generator.  The
    normalise and guide stages run one after the other and before the cost stage, which each frees."""
    u, v, h, w, _ = lf.views.shape
    passes = []  # (options naming the weights, views at once)
    if config.normalise in GENERATOR_METHODS:
        batch = 1 if config.normalise in CENTRE_METHODS else min(u * v, int(config.normalise_options.get("batch_size", 8)))
        passes.append((config.normalise_options, batch))
    if config.guide in GENERATOR_METHODS:  # applied to the centre view alone
        passes.append((config.guide_options, 1))
    if not passes:
        return 0  # no generator: torch is not imported for the estimate
    from depth.illumination.cgan import generator_peak_bytes

    return max((generator_peak_bytes(_generator_config(options), h, w, n) for options, n in passes), default=0)


def _peak_bytes(lf: LightField, config: DepthConfig, n_labels: int) -> int:
    """What :func:`estimate` holds at its peak (estimate): the larger of the CGAN's passes and the cost
    stage (with the stages after it), beside the input and the normalised views."""
    device = _cost_device(config) if _uses_batched_cost(config) else "cpu"
    stages = max(_generator_stage_bytes(lf, config), _cost_stage_bytes(lf, config, n_labels, device))
    return stages + 2 * lf.views.nbytes


def _detail_share(config: DepthConfig, saturated_share: Callable[[], float]) -> float | None:
    """The ZNCC share of the sub-label refinement's volume; None where it is the matched volume
    (``subpixel_zncc_weight`` None or the cut's own share, no ZNCC term, or clipped views).
    ``saturated_share()`` (the share of clipped samples) is called only when the other rules leave
    the choice to it: it is a pass over the whole light field."""
    share = config.subpixel_zncc_weight
    if share is None or config.zncc_weight <= 0 or math.isclose(share, config.zncc_weight):
        return None
    if saturated_share() > config.subpixel_max_saturated_share:
        return None
    return float(share)


def _detail_volume(c_mu: np.ndarray, matched: np.ndarray, t: float) -> np.ndarray:
    """``(1 - t) C_μ + t · matched`` (L, H, W) float32: both filtered alike, and the guided filter is
    linear in its input, so this is the filtered blend with ``t`` times the matched ZNCC share
    (``t`` = 0: C_μ itself, no copy)."""
    if t == 0.0:
        return c_mu
    out = np.subtract(matched, c_mu, dtype=np.float32)
    out *= np.float32(t)
    out += c_mu
    return out


def _pair_blend(volume: np.ndarray, views: np.ndarray, disparities: np.ndarray, offsets: list[tuple[int, int]],
                config: DepthConfig, sigma: float, shift_method: str, diagnostics: dict[str, Any]) -> np.ndarray:
    """``volume`` with the opposite-pair cost of :mod:`depth.estimation.specular_pairs` blended in:
    share ``pair_weight`` everywhere, rising to ``pair_saturated_weight`` where the centre view clips."""
    from depth.estimation.specular_pairs import blend_pairs, opposite_pairs, pair_zncc_volume, saturation_share_map

    step = config.pair_view_step
    chosen = [(du, dv) for du, dv in offsets if du % step == 0 and dv % step == 0]
    n_pairs = len(opposite_pairs(chosen))
    if not n_pairs:
        chosen = offsets
        n_pairs = len(opposite_pairs(chosen))
    if not n_pairs:
        diagnostics["pairs"] = {"n_pairs": 0}
        return volume
    u_n, v_n = views.shape[:2]
    pairs = pair_zncc_volume(views, disparities, chosen, config.zncc_radius, sigma,
                             "cubic" if shift_method == "cubic" else "phase", _threads(config))
    near = saturation_share_map(views[u_n // 2, v_n // 2], SATURATION_LEVEL)
    share = config.pair_weight + (config.pair_saturated_weight - config.pair_weight) * near
    diagnostics["pairs"] = {"n_pairs": n_pairs, "mean_share": float(np.mean(share))}
    return blend_pairs(volume, pairs, share)


def _exposure_gain(lf: LightField) -> float | None:
    """The gain that stretches a dark light field (e.g. 12-bit data in uint16) so that its centre
    view's 99.9th percentile is 0.9, or None when it is bright enough (or black)."""
    top = float(np.percentile(lf.views[lf.centre_index], 99.9))
    return None if top >= 0.5 or top <= 0 else 0.9 / top


def _auto_exposure(lf: LightField, diagnostics: dict[str, Any]) -> LightField:
    """``lf`` stretched by :func:`_exposure_gain` (the gain goes into ``diagnostics``)."""
    gain = _exposure_gain(lf)
    if gain is None:
        return lf
    diagnostics["exposure_gain"] = gain
    return LightField(views=_expose(lf.views, gain), metadata=lf.metadata, ground_truth=lf.ground_truth,
                      validity=lf.validity)


def _expose(views: np.ndarray, gain: float) -> np.ndarray:
    """``views`` (any shape, intensities) times ``gain``, clipped to [0, 1], float32."""
    return np.clip(views * np.float32(gain), 0.0, 1.0)


def _exposed_centre_view(lf: LightField, auto_exposure: bool) -> np.ndarray:
    """The centre view (H, W, 3) as :func:`_auto_exposure` would leave it, without copying the other views."""
    gain = _exposure_gain(lf) if auto_exposure else None
    return lf.centre_view if gain is None else _expose(lf.centre_view, gain)


def _view_offsets(lf: LightField, radius: int | None) -> list[tuple[int, int]]:
    u, v = lf.angular_shape
    uc, vc = lf.centre_index
    return [(a - uc, b - vc) for a in range(u) for b in range(v)
            if (a, b) != (uc, vc) and (radius is None or max(abs(a - uc), abs(b - vc)) <= radius)]


def _apply_curvature(disparity: np.ndarray, path: str) -> np.ndarray:
    """Correct field curvature (Eq. 4) with a ``depth.lightfield.calibrate`` result stored at ``path``."""
    from depth.lightfield import calibrate

    return np.asarray(calibrate.correct_disparity(disparity, calibrate.load_calibration(path)), np.float32)


def estimate(lightfield: LightField, config: DepthConfig | None = None,
             progress: Callable[[str, float], None] | None = None,
             track_memory: bool = True, keep_evidence: bool = False,
             keep_stages: bool = False) -> tuple[np.ndarray, Heightfield, dict[str, Any]]:
    """Disparity (H, W) float32 px of the centre view, its :class:`Heightfield`, and diagnostics.

    ``keep_evidence`` adds the uncertainty evidence maps (``diagnostics["evidence"]``, arrays) for
    the calibration in ``depth.bench.uncertainty``.  ``keep_stages`` adds the disparity (px, (H, W)
    float32) after each stage of the optimisation (``diagnostics["stage_disparity"]``: WTA and
    parabola on C_μ before the ZNCC term, on the matched volume before and after the cost-slice
    filter, the graph cut's whole labels, the sub-label refinement, the hole filling), to see
    which stage loses the relief (``palpation.bench_detail``).
    ``progress(stage, fraction)`` is called as stages start (0.0), advance and end (1.0).
    ``diagnostics`` holds per-stage ``time_s``, ``cpu_s`` and ``peak_mib`` (tracemalloc: the
    NumPy / OpenCV / scipy.fft arrays a stage allocates beyond what it started with; PyMaxflow's
    C++ graph is not traced), the process's peak RSS, the label grid and where it came from,
    the noise σ and the truncations used, the views left out, the inlier share, Eq. 12's
    energies before and after the cut, the texture share, and the configuration.  Views that
    cannot be used are left out with a :class:`DepthWarning` naming them.
    """
    config = config or DepthConfig()
    lf = lightfield
    if not isinstance(lf, LightField):
        raise DepthError(f"estimate() needs a depth.lightfield.model.LightField, got {type(lf).__name__}")
    n_labels = label_count(lf, config)
    _check_input(lf, config, n_labels)
    diagnostics: dict[str, Any] = {"config": asdict(config)}
    timer = _StageTimer(diagnostics, progress, track_memory)
    try:
        return _run(lf, config, timer, diagnostics, progress, keep_evidence, keep_stages)
    finally:
        timer.close()


def _labels_for(lf: LightField, config: DepthConfig, lo: float, hi: float, from_data: bool) -> int:
    """The label count: given, else 25 or enough for ``max_label_step_px`` over a swept range."""
    if config.n_labels is not None or lf.metadata.get("n_labels") is not None or not from_data:
        return label_count(lf, config)
    return max(DEFAULT_N_LABELS, int(math.ceil((hi - lo) / config.max_label_step_px)) + 1)


def _coarse(lf_n: LightField, config: DepthConfig, offsets: list[tuple[int, int]], diagnostics: dict
            ) -> tuple[np.ndarray | None, Any, tuple[float, float] | None]:
    """Saturated/black sample weights, the given range, and the coarse sweep where it is needed."""
    views = lf_n.views
    given = given_disparity_range(lf_n, config)
    need_coarse = (config.photometric not in ("none", "lowpass_naive", "gain") or config.sample_weights
                   or (given is None and config.range_from_data))
    base_w = None
    if config.sample_weights or config.exclude_bad_views:
        peak = channel_max(views)  # one pass: the weights and the clipped share (the "auto" shift's rule)
        diagnostics["saturated_share"] = float(np.mean(peak >= SATURATION_LEVEL))
        base_w = saturation_weights(views, peak)
        del peak
    coarse = None
    if need_coarse:
        search = given if given is not None else (config.sweep_min, config.sweep_max)
        if given is not None:  # a given range: sweep it (padded) only for the alignment map
            pad = 0.1 * (search[1] - search[0])
            search = (search[0] - pad, search[1] + pad)
        span = search[1] - search[0]
        coarse = coarse_sweep(views, offsets, search, step_px=min(0.05, span / 40), weights=base_w,
                              min_pad_px=config.range_min_pad_px)
        diagnostics["coarse"] = {"range_px": list(coarse.range_px), "spread_px": list(coarse.spread_px),
                                 "confident_share": coarse.confident_share, "searched_px": list(search)}
    return base_w, coarse, given


def _run(lf, config, timer, diagnostics, progress, keep_evidence=False, keep_stages=False):
    def normalise():
        out, centre_pass = normalise_lightfield_with_centre_pass(lf, config.normalise, **config.normalise_options)
        return (_auto_exposure(out, diagnostics) if config.auto_exposure else out), centre_pass

    # centre_pass: the generator's output of the input's centre view where the normalisation ran it
    # ("cgan_shared"), for a CGAN guide of the same view and weights (the chain runs the generator once)
    lf_n, centre_pass = timer.run("normalise", normalise)
    views = lf_n.views
    u_n, v_n, h, w, _ = views.shape
    offsets = _view_offsets(lf_n, config.view_radius)

    base_w, coarse, given = timer.run("coarse", lambda: _coarse(lf_n, config, offsets, diagnostics))
    if given is not None:
        disp_lo, disp_hi = given
        diagnostics["range_source"] = "config" if config.disp_min is not None else "metadata"
    elif coarse is not None and config.range_from_data:
        disp_lo, disp_hi = coarse.range_px
        diagnostics["range_source"] = "coarse sweep"
    else:
        disp_lo, disp_hi = DEFAULT_DISPARITY_RANGE
        diagnostics["range_source"] = "default"
    n_labels = _labels_for(lf_n, config, disp_lo, disp_hi, diagnostics["range_source"] == "coarse sweep")
    _check_input(lf_n, config, n_labels)
    disparities, kappa = label_disparities(disp_lo, disp_hi, n_labels)
    diagnostics.update(disp_min=disp_lo, disp_max=disp_hi, n_labels=n_labels, label_step_px=kappa)
    coarse_map = coarse.disparity if coarse is not None else None
    stage_maps: dict[str, np.ndarray] = {}
    if keep_stages:
        diagnostics["stage_disparity"] = stage_maps

    def keep(name: str, volume_or_labels: np.ndarray) -> None:
        """The disparity after a stage: WTA and parabola on a volume (L, H, W), or labels (H, W) as they are."""
        if keep_stages:
            frac = (subpixel_refine(volume_or_labels, np.argmin(volume_or_labels, axis=0))
                    if volume_or_labels.ndim == 3 else volume_or_labels.astype(np.float64))
            stage_maps[name] = (disp_lo + frac * kappa).astype(np.float32)

    def photometric():
        sigma = max(noise_sigma(views), QUANTISATION_SIGMA)
        flat = flat_field(views, coarse_map, offsets, config.photometric, config.photometric_sigma_px, base_w,
                          threads=_threads(config), **flat_field_options(config))
        bad = bad_views(views, base_w, flat if config.photometric != "none" else None, offsets) \
            if config.exclude_bad_views else {}
        if (0, 0) in bad:
            raise DepthError(f"the centre view is unusable ({bad[(0, 0)]}): depth needs it as the reference")
        kept = [o for o in offsets if o not in bad]
        if bad:
            names = "; ".join(f"view ({lf_n.centre_index[0] + du}, {lf_n.centre_index[1] + dv}) {why}"
                              for (du, dv), why in sorted(bad.items()))
            if len(kept) < 2:
                raise DepthError(f"only {len(kept)} usable views besides the centre remain after leaving out "
                                 f"{len(bad)}: {names}")
            warnings.warn(f"depth: left out {len(bad)} of {len(offsets)} views: {names}", DepthWarning, stacklevel=4)
        weights = None
        if config.sample_weights and coarse_map is not None:
            weights = sample_weights(flat.views, sigma, coarse_map, kept, base=base_w, specular=config.specular_weights)
        diagnostics["noise_sigma"] = sigma
        diagnostics["excluded_views"] = {f"{lf_n.centre_index[0] + du},{lf_n.centre_index[1] + dv}": why
                                         for (du, dv), why in bad.items()}
        if flat.log_gain_rms:
            diagnostics["photometric"] = {"mode": config.photometric, **flat_field_options(config),
                                          "max_log_gain_rms": max(flat.log_gain_rms.values()),
                                          "max_residual_rms": max(flat.residual_rms.values() or [0.0])}
        diagnostics["weighted_share"] = 0.0 if weights is None else float(np.mean(weights < 0.999))
        view_w = None
        if config.noise_weights:
            view_w = view_noise_weights(flat.views, kept)
            diagnostics["view_weight_min"] = min(view_w.values()) if view_w else 1.0
        return flat.views, weights, kept, sigma, view_w

    views, weights, offsets, sigma, view_w = timer.run("photometric", photometric)
    if config.tau_from_noise:
        sigma_diff = math.sqrt(2.0) * sigma
        tau1 = min(config.tau1, config.tau_noise_factor * sigma_diff)
        tau2 = min(config.tau2, (config.tau_noise_factor * sigma_diff) ** 2 / 2.0)
        tau_ssd = min(config.tau1, (config.tau_noise_factor * sigma_diff) ** 2)
    else:
        tau1, tau2, tau_ssd = config.tau1, config.tau2, config.tau1
    diagnostics.update(tau1=tau1, tau2=tau2, tau_ssd=tau_ssd)
    shift_method = config.shift_method
    use_pairs = config.pair_weight > 0 or config.pair_saturated_weight > 0

    @functools.cache
    def saturated_share() -> float:
        """The share of clipped samples: one pass over the whole light field, made the first time a
        rule asks (the "auto" shift, the detail refinement's share), at most once."""
        if "saturated_share" not in diagnostics:  # the coarse stage measured it with the sample weights
            diagnostics["saturated_share"] = float(np.mean(channel_max(lf_n.views) >= SATURATION_LEVEL))
        return diagnostics["saturated_share"]

    if shift_method == "auto":
        shift_method = "cubic" if saturated_share() > config.auto_cubic_saturated_share else "phase"
    diagnostics["shift_method"] = shift_method
    ref = views[lf_n.centre_index]
    if config.guide is not None:
        def guide():
            centre = _exposed_centre_view(lf, config.auto_exposure)
            known = {"centre_pass": centre_pass} if centre_pass is not None and config.guide in PASS_METHODS else {}
            return normalise_views(centre[None], config.guide, **config.guide_options, **known)[0]

        ref = timer.run("guide", guide)
    centre_pass = None  # the guide has run: the pass is not held through the cost stage

    def values():
        out = np.empty((u_n, v_n, h, w), np.float32)

        def row(a: int) -> None:
            for b in range(v_n):
                out[a, b] = value_channel(views[a, b], config.bilateral_diameter,
                                          config.bilateral_sigma_colour, config.bilateral_sigma_space)

        run_strips(row, range(u_n), _threads(config))  # OpenCV releases the GIL: rows of views on every core
        return out

    need_mu2 = config.cost == "mu"
    vals = timer.run("value", values) if need_mu2 else None
    diagnostics["n_views_matched"] = len(offsets)
    validity = lf_n.validity if config.use_validity else None
    diagnostics["validity_weighted"] = validity is not None or weights is not None
    split: dict[str, np.ndarray] = {}

    def cost():
        def view_progress(done, total):
            if progress is not None:
                progress("cost", done / total)

        lum = {} if want_luminance else None
        kwargs = dict(tau1=tau1, tau2=tau2, tau_ssd=tau_ssd, window_radius=config.window_radius,
                      alpha_mu1=config.alpha_mu1, alpha_mu2=config.alpha_mu2, view_offsets=offsets,
                      progress=view_progress, with_mu2=need_mu2,
                      gradient_norm="absolute" if config.cost == "jeon" else "squared",
                      validity=validity, sample_weights=weights, view_weights=view_w,
                      split_labels=split if config.uncertainty else None)
        if _uses_batched_cost(config, shift_method):
            device = _cost_device(config)
            diagnostics["cost_device"] = device
            c_mu1, c_mu2 = build_cost_volumes_batched(views, vals, disparities, shift_method=shift_method,
                                                      device=device, threads=_threads(config),
                                                      budget_bytes=config.cost_batch_bytes, luminance=lum, **kwargs)
        else:
            diagnostics["cost_device"] = "cpu (OpenCV)"
            c_mu1, c_mu2 = build_cost_volumes(views, vals, disparities, shift_method=shift_method,
                                              workers=_threads(config), **kwargs)
        grey = None  # the refinement's C_μ on the grey image (subpixel_detail_cost="luminance")
        if lum is not None:
            grey = combine_costs(lum["c_mu1"], c_mu2, config.alpha_mu) if need_mu2 else lum["c_mu1"]
        if not need_mu2:
            return c_mu1, grey
        out = combine_costs(c_mu1, c_mu2, config.alpha_mu)
        del c_mu1, c_mu2
        return out, grey

    use_zncc = config.zncc_weight > 0 and min(h, w) >= config.zncc_min_size_px
    # the ZNCC share of the detail-keeping refinement's volume (None: the refinement uses the matched
    # volume), known before the cost stage so that it sums the grey-image C_μ only where it is used;
    # _check_input refused "luminance" without the batched stage, "auto" resolves to a batched shift
    detail_share = _detail_share(config, saturated_share) if (config.subpixel and use_zncc) else None
    want_luminance = (detail_share is not None
                      and _detail_cost(config, lf_n.validity is not None) == "luminance")
    diagnostics["subpixel_detail_cost"] = "luminance" if want_luminance else "c_mu"
    volume, grey_volume = timer.run("cost", cost)
    diagnostics["zncc"] = use_zncc
    if use_zncc:
        zncc_views = [(du, dv) for du, dv in offsets if du % config.zncc_view_step == 0
                      and dv % config.zncc_view_step == 0]
        if len(zncc_views) < config.zncc_min_views:  # a 5x5 light field, the `fast` preset: all views
            zncc_views = offsets
        diagnostics["n_views_zncc"] = len(zncc_views)
        keep("c_mu", volume)
        zncc_weights = None
        if validity is not None:  # a view's mean validity (a lenslet camera's corner views: a few %)
            uc_n, vc_n = lf_n.centre_index
            zncc_weights = {(du, dv): float(np.mean(validity[uc_n + du, vc_n + dv])) for du, dv in zncc_views}

        def zncc():
            from depth.estimation.zncc import blend_zncc, zncc_cost_volume

            c_zncc = zncc_cost_volume(views, disparities, zncc_views, config.zncc_radius, sigma,
                                      "cubic" if shift_method == "cubic" else "phase", zncc_weights,
                                      _threads(config), weights if config.zncc_sample_weights else None)
            return blend_zncc(volume, c_zncc, config.zncc_weight)

        # the paper's C_μ is kept for z_std_m's evidence and, unless the grey image's stands in, for the refinement
        keep_c_mu = config.uncertainty or (detail_share is not None and grey_volume is None)
        evidence_volume = volume if keep_c_mu else None
        volume = timer.run("zncc", zncc)
    else:
        evidence_volume = None
    if use_pairs and (not config.pair_only_when_clipped or saturated_share() > config.auto_cubic_saturated_share):
        volume = timer.run("pairs", lambda: _pair_blend(volume, views, disparities, offsets, config, sigma,
                                                        shift_method, diagnostics))
    keep("matched", volume)
    if config.cost_filter:
        def filtered():
            guide = GuidedFilter(ref, config.filter_radius, config.filter_eps)  # one guide for both volumes
            out = filter_cost_volume(volume, guide, threads=_threads(config))
            ev, grey = (None if vol is None else filter_cost_volume(vol, guide, threads=_threads(config))
                        for vol in (evidence_volume, grey_volume))
            return out, ev, grey

        volume, evidence_volume, grey_volume = timer.run("filter", filtered)
    keep("filter", volume)
    anchor, inliers, confidence = timer.run("confidence",
                                            lambda: confident_labels(volume, config.confidence_quantile))
    gc_volume, shadow_w = volume, None
    if config.shadow_fill or (config.shadow_graph_cut and config.graph_cut):
        def shadow():
            from depth.estimation.texture_confidence import shadow_confidence

            weight, shadow_sigma = shadow_confidence(views[lf_n.centre_index], sigma, config.shadow_dark_level)
            diagnostics["shadow"] = {"low_share": float(np.mean(weight < 0.5)), "noise_sigma": shadow_sigma}
            return None if float(weight.min()) >= 1.0 else weight

        shadow_w = timer.run("shadow", shadow)
    if shadow_w is not None and config.shadow_graph_cut and config.graph_cut:
        from depth.estimation.texture_confidence import apply_data_confidence

        gc_volume = apply_data_confidence(volume, shadow_w)
        inliers = inliers & (shadow_w >= 0.5)
    diagnostics["inlier_share"] = float(inliers.mean())
    labels = anchor
    if config.graph_cut:
        def cut():
            return graph_cut(gc_volume, anchor, inliers, config.lambda1, config.lambda2,
                             config.smooth_truncation, config.gc_cycles)

        labels = timer.run("graph_cut", cut)
        energy = {k: eq12_energy(lab, gc_volume, anchor, inliers, config.lambda1, config.lambda2,
                                 config.smooth_truncation) for k, lab in (("wta", anchor), ("graph_cut", labels))}
        diagnostics["eq12_energy"] = energy
    del gc_volume
    keep("graph_cut", labels)
    if config.weighted_median:
        labels = timer.run("wmf", lambda: weighted_median_filter(labels, n_labels, ref,
                                                                 config.wmf_radius, config.wmf_eps))
    if config.subpixel:
        def refine_labels():
            share = detail_share  # set only where C_μ (or the grey image's) was kept for it
            diagnostics["subpixel_zncc_weight"] = (config.zncc_weight if use_zncc else 0.0) if share is None else share
            base = evidence_volume if grey_volume is None else grey_volume
            detail = volume if share is None else _detail_volume(base, volume, share / config.zncc_weight)
            search = config.subpixel_search_labels if share is not None else (
                config.subpixel_clipped_search_labels if config.subpixel_clipped_search_labels
                and saturated_share() > config.subpixel_max_saturated_share else 0)
            return subpixel_refine(detail, labels, search)

        fractional = timer.run("subpixel", refine_labels)
    else:
        fractional = labels.astype(np.float32)
    disparity = (disp_lo + fractional * kappa).astype(np.float32)
    keep("subpixel", fractional)
    evidence = None
    if not config.uncertainty:
        evidence_volume = None
    if config.uncertainty:
        from depth.estimation.uncertainty import cost_evidence

        if evidence_volume is None:
            evidence = cost_evidence(volume, labels, confidence, split, kappa, ref, sigma, offsets)
        else:  # the calibrated evidence is C_μ's curve and peak ratio at the chosen label (measured)
            evidence = cost_evidence(evidence_volume, labels, confident_labels(evidence_volume, 0.5)[2], split,
                                     kappa, ref, sigma, offsets)
    del volume, evidence_volume, grey_volume
    if config.hole_filling:
        def refine():
            mask = texture_mask(ref, config.enhance_radius, config.enhance_eps, config.enhance_boost,
                                config.bradley_window, config.bradley_t)
            diagnostics["texture_share"] = float(mask.mean())
            return hole_fill(disparity, mask, config.hole_window, config.hole_fill_mode, confidence)

        disparity = timer.run("hole_fill", refine)
        if keep_stages:
            stage_maps["hole_fill"] = disparity.copy()
    if shadow_w is not None and config.shadow_fill:
        from depth.estimation.texture_confidence import fill_from_confident

        disparity = timer.run("shadow_fill", lambda: fill_from_confident(disparity, shadow_w))
        if keep_stages:
            stage_maps["shadow_fill"] = disparity.copy()
    if config.curvature_calibration:
        disparity = timer.run("curvature", lambda: _apply_curvature(disparity, config.curvature_calibration))
    dpd = config.depth_per_disparity_m or float(lf.metadata.get("depth_per_disparity_m",
                                                                DEFAULT_DEPTH_PER_DISPARITY_M))
    z_std = None
    if evidence is not None:
        sigma_d = timer.run("uncertainty", lambda: disparity_std(evidence, disparity, kappa))
        diagnostics["disparity_std_median_px"] = float(np.median(sigma_d))
        diagnostics["uncertainty_calibrated"] = load_calibration() is not None
        if keep_evidence:
            diagnostics["evidence"] = evidence
        z_std = (sigma_d * dpd).astype(np.float32)

    def heightfield():
        meta = {"source": lf.metadata.get("source", "unknown"), "generator": "depth.pipeline",
                "depth_per_disparity_m": dpd, "disp_min": disp_lo, "disp_max": disp_hi,
                "range_source": diagnostics["range_source"],
                "n_labels": n_labels, "normalise": config.normalise, "cost": config.cost,
                "photometric": config.photometric, "shift_method": shift_method,
                "excluded_views": sorted(diagnostics.get("excluded_views", {})),
                "scale_assumed": "depth_per_disparity_m" not in lf.metadata and config.depth_per_disparity_m is None}
        return Heightfield(z=disparity_to_height(disparity, dpd), spacing_m=_spacing(lf, config), metadata=meta,
                           z_std_m=z_std)

    hf = timer.run("heightfield", heightfield)
    diagnostics["total_time_s"] = float(sum(s["time_s"] for s in timer.stages.values()))
    diagnostics["total_cpu_s"] = float(sum(s["cpu_s"] for s in timer.stages.values()))
    diagnostics["process_peak_rss_mib"] = _peak_rss_mib()
    return disparity, hf, diagnostics


def _peak_rss_mib() -> float | None:
    """The process's peak resident set so far (MiB; None where ``resource`` is missing)."""
    try:
        import resource
    except ImportError:  # Windows
        return None
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


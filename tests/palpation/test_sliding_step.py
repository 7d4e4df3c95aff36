"""Where the largest sliding force step of bench-noise's tuning surface comes from (force_quality.md §4).

On the clean 80 µm tuning surface at 10 mm/s the largest tick-to-tick step while sliding is about
0.21 N in the rendered force (0.19 N with the former 2 mm patch of the local Wiener filter, which
smoothed more of that surface's fine relief); the safety envelope's rate limit caps what is sent at
0.2 N per tick.  It is asked for by the contact itself (the rendered force, before the envelope),
on a sliding (not sticking) tick, as the force's lateral component swings while the proxy crosses
the surface's steep grid-scale relief; it does not depend on the tip below 50 µm and falls with a
larger tip, which smooths that relief.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from palpation.metrics import max_force_step, steady_sliding_mask
from palpation.noise_bench import generated_surface
from palpation.safety import SafetyParams
from palpation.simulate import simulate
from palpation.surface import SurfaceParams


def _run(hf, tip_radius_m: float):
    sim = simulate(hf, "raster", speed_mm_s=10.0, seed=0, lines=3, profile="sim",
                   surface_params=replace(SurfaceParams(), tip_radius_m=tip_radius_m))
    return sim.trace, steady_sliding_mask(sim.trace)


def test_the_largest_sliding_step_is_the_relief_crossed_not_noise_or_the_envelope():
    hf = generated_surface(80e-6)
    trace, mask = _run(hf, 50e-6)
    commanded = max_force_step(trace, mask)
    rendered = max_force_step(trace, mask, column="render_force")
    cap = SafetyParams().max_rate_n_per_s * 1e-3  # the envelope's rate limit per 1 ms tick, N
    assert 0.15 < rendered < 0.25                                      # measured 0.212 N: asked for by the contact itself
    assert commanded <= cap + 1e-9 and commanded >= 0.95 * min(rendered, cap)  # what the envelope lets through
    force = trace.vec("render_force", "n")
    step = np.linalg.norm(np.diff(force, axis=0), axis=1)
    k = int(np.argmax(np.where(mask[1:] & mask[:-1], step, 0.0)))
    assert trace["sticking"][k] == 0 and trace["sticking"][k + 1] == 0  # sliding, not a stick-slip release
    d = force[k + 1] - force[k]
    assert np.hypot(d[0], d[1]) > 2.0 * abs(d[2])                     # the lateral component swings
    assert max_force_step(*_run(hf, 10e-6), column="render_force") >= 0.9 * rendered   # a smaller tip changes nothing
    assert max_force_step(*_run(hf, 200e-6), column="render_force") < 0.7 * rendered   # a larger one smooths the relief

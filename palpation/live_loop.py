"""The servo loop as the servo process runs it: :class:`~palpation.servo.ServoLoop` plus live controls.

:class:`LiveLoop` builds, from a heightfield and a :class:`~palpation.realtime.ServoSpec`,
exactly what ``palpate --sim`` runs -- :func:`~palpation.scene.place_heightfield`,
:func:`~palpation.scene.build_surface`, :class:`~palpation.render.RenderParams`, the
:class:`~palpation.servo.ServoLoop` with its safety envelope and trace recorder, paced by its
:class:`~palpation.servo.RealTimeClock` -- and adds what a live session needs:

* the device point of every tick (the device is wrapped in a tap that keeps its last
  reading) and the proxy, both in the heightfield's frame for the viewer;
* parameter changes between ticks: ``stiffness_n_per_m`` (clamped to the device's maximum),
  ``friction`` (the kinetic Coulomb coefficient; the static one keeps the default ratio
  ``mu_static / mu_kinetic = 1.4``), ``height_gain`` (a new placement: the surface is
  rebuilt from the band-limited heights cached at the start -- a 3-4 ms pause for a 384 x 384
  grid, against 30+ ms for a full rebuild -- and a fresh loop takes over with the same device
  and recorder, so the safety envelope re-engages and ramps in: the surface jumped under the
  stylus, and a force step must not reach the hand);
* the tissue under the surface (``ServoSpec.tissue``: rigid, the default skin or a tissue
  file), tabulated for the device and placement as ``palpate --sim --tissue`` does;
* the independent force deadline (:class:`~palpation.deadline.ForceDeadline`, started by
  :meth:`LiveLoop.deadline_running`), shared by every loop the session builds, and one list
  of safety events across them (in the trace's metadata, ``safety_events``, and the HUD).
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import numpy as np

from depth.estimation.heightfield import Heightfield
from devices.base import DeviceError, DeviceInfo, DeviceState, HapticDevice
from palpation.deadline import ForceDeadline
from palpation.render import RenderParams
from palpation.safety import SafetyEvent, SafetyParams
from palpation.scene import DEFAULT_SCALE, Scene, build_surface, place_heightfield
from palpation.servo import RealTimeClock, ServoLoop
from palpation.surface import SurfaceParams, touchable_heights
from palpation.tissue import Tissue, TissueParams, build_tissue, tissue_from_option
from palpation.trace import TraceRecorder, save_trace

__all__ = ["LiveLoop", "DeviceTap", "STATIC_TO_KINETIC", "prepare_touchable"]

#: mu_static / mu_kinetic kept when the viewer changes "friction" (RenderParams' defaults 0.35 / 0.25).
STATIC_TO_KINETIC = RenderParams().mu_static / RenderParams().mu_kinetic


def prepare_touchable(heightfield: Heightfield, progress: Any = None) -> np.ndarray:
    """The live session's touchable heights (float64, metres; :func:`~palpation.surface.touchable_heights`
    with the default :class:`~palpation.surface.SurfaceParams`, driven by ``z_std_m`` when the
    heightfield has it): the slow part of a session's start, seconds to minutes on a large fine
    map (``assets/docs/reports/surface_prepare.md``), so :class:`palpation.realtime.ServoProcess`
    runs it before its start limit counts.  ``progress``: a ``tqdm`` bar
    (:func:`palpation.surface.surface_progress`)."""
    return touchable_heights(heightfield.z, heightfield.spacing_m, SurfaceParams(), heightfield.z_std_m, progress)



class DeviceTap(HapticDevice):
    """Wraps a device and keeps its last reading (``last_state``); everything else passes through."""

    def __init__(self, device: HapticDevice) -> None:
        self.inner = device
        self.last_state: DeviceState | None = None

    @property
    def info(self) -> DeviceInfo:
        return self.inner.info

    @property
    def finished(self) -> bool:
        """A scripted device (``sim:``) says when its stroke is over."""
        return bool(getattr(self.inner, "finished", False))

    def open(self) -> None:
        self.inner.open()

    def close(self) -> None:
        self.inner.close()

    def read(self) -> DeviceState:
        state = self.inner.read()
        self.last_state = state
        return state

    def write_force(self, force_n: np.ndarray) -> None:
        self.inner.write_force(force_n)

    def zero(self) -> None:
        self.inner.zero()

    def emergency_zero(self) -> None:
        self.inner.emergency_zero()


class LiveLoop:
    """One live session's servo loop (see the module docstring).  Build, then :meth:`attach`."""

    def __init__(self, heightfield: Heightfield, spec: Any, touchable: np.ndarray | None = None) -> None:
        self.heightfield = heightfield
        self.spec = spec
        self.scale = DEFAULT_SCALE if spec.scale is None else float(spec.scale)
        self.height_gain = float(spec.height_gain)
        self.scene: Scene | None = None
        self.surface = None
        self.info: DeviceInfo | None = None
        self.servo: ServoLoop | None = None
        self.tap: DeviceTap | None = None
        self.recorder = TraceRecorder(capacity=1 << 16, metadata={"source": "palpate view"})
        self.messages: list[str] = []
        self._render = RenderParams()
        self._clock: RealTimeClock | None = None
        # the touchable heights when the caller prepared them (prepare_touchable), else built in place()
        self._bandlimited: np.ndarray | None = None if touchable is None else np.asarray(touchable, dtype=np.float64)
        self.deadline: ForceDeadline | None = None
        self.events: list[SafetyEvent] = []
        self.tissue_params: TissueParams | None = tissue_from_option(getattr(spec, "tissue", None))
        self.tissue: Tissue | None = None

    def to_device(self, p_hf: np.ndarray) -> np.ndarray:
        """Heightfield frame -> device frame under the current placement."""
        return self.scene.to_device(p_hf)

    def place(self, info: DeviceInfo) -> None:
        """Place the skin in the workspace of ``info`` and build its surface (before a device
        that needs them exists: the simulated stylus scripts its stroke over that surface)."""
        self.info = info
        self.scene = place_heightfield(self.heightfield, info, scale=self.scale, height_gain=self.height_gain)
        if self._bandlimited is None:  # the slow part (denoise + band-limit), once per session
            self._bandlimited = prepare_touchable(self.heightfield)
        self.surface = build_surface(self.heightfield, self.scene, SurfaceParams(), bandlimited=self._bandlimited)
        # tabulated for this placement, again on a new height gain: about 1 ms for the default skin,
        # up to about 0.4 s with a file's inclusions the first time and some 15 ms on a new height gain
        # (the per-node law is cached: palpation.tissue._node_force); between ticks, the force deadline
        # zeroes the device meanwhile and the new loop re-engages, so a pause stays safe
        if self.tissue_params is not None:
            self.tissue = build_tissue(self.tissue_params, self.scene.z_scale, info, origin_m=self.scene.origin_m[:2],
                                       scale=self.scene.scale, extent_m=self.heightfield.extent_m)

    def attach(self, device: HapticDevice) -> None:
        """Build the loop on ``device`` (already open), placing the skin in its workspace."""
        self.tap = DeviceTap(device)
        self.deadline = ForceDeadline(self.tap.emergency_zero, SafetyParams().deadline_s)
        if self.scene is None or self.info != device.info:
            self.place(device.info)
        changes = {}
        if self.spec.stiffness_n_per_m is not None:  # refused above the device's maximum, as palpate --sim does
            changes["stiffness_n_per_m"] = float(self.spec.stiffness_n_per_m)
        if self.spec.friction is not None:
            changes.update(self._friction_fields(float(self.spec.friction)))
        self._render = self._render.with_changes(**changes)
        self._make_servo()  # the loop checks the parameters against the device
        self.recorder.metadata.update({
            "device": device.info.name, "uri": self.spec.device_uri, "period_s": 1.0 / self.spec.rate_hz,
            "heightfield": self.spec.heightfield_path or "", "realtime": True,
            "initial_parameters": self.parameters(), "parameter_changes": [],
        })
        self._note_parameters()

    def _note_parameters(self) -> None:
        """Keep the trace's metadata on the parameters in force (as ``palpate --sim`` writes them)."""
        self.recorder.metadata.update({"scene": self.scene.as_dict(), "render_params": vars(self._render)})

    def _friction_fields(self, mu_kinetic: float) -> dict[str, float]:
        return {"mu_kinetic": mu_kinetic, "mu_static": mu_kinetic * STATIC_TO_KINETIC}

    def _update_render(self, **changes: float) -> None:
        """Queue new contact parameters on the loop (which checks them against the device)."""
        params = self._render.with_changes(**changes)
        self._collecting_warnings(self.servo.update_params, params)
        self._render = params

    def _collecting_warnings(self, func: Any, *args: Any) -> Any:
        """Call ``func``; its warnings go to :attr:`messages` (reported at the end), not stderr."""
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            out = func(*args)
        for warning in caught:
            if str(warning.message) not in self.messages:  # each warning once per session
                self.messages.append(str(warning.message))
        return out

    def _make_servo(self) -> None:
        self.servo = self._collecting_warnings(
            lambda: ServoLoop(self.tap, self.surface, self._render, scene=self.scene, recorder=self.recorder,
                              period_s=1.0 / self.spec.rate_hz, deadline=self.deadline or False,
                              tissue=self.tissue))
        self.servo.safety.events = self.events  # one list across the loops of the session
        self.servo.in_tick_watchdog = True  # the live loop always runs on the real-time clock
        if hasattr(self.tap.inner, "set_mapping"):
            self.tap.inner.set_mapping(self.scene.to_device)

    # -- the loop ------------------------------------------------------------------------------
    def deadline_running(self) -> ForceDeadline | Any:
        """Context manager: the force deadline runs inside it (none before :meth:`attach`)."""
        import contextlib

        return self.deadline if self.deadline is not None else contextlib.nullcontext()

    def between_ticks(self) -> None:
        """Work that must not happen inside a tick: drain the trace recorder's ring."""
        if self.recorder.pending:
            self.recorder.drain()

    def clock(self) -> RealTimeClock:
        """The real-time clock of the servo loop (started)."""
        self._clock = RealTimeClock(1.0 / self.spec.rate_hz)
        self._clock.start()
        return self._clock

    def tick(self, t_s: float, lateness_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float]:
        """Run one tick; returns (device point, proxy, force, contact, engaged) for the live state.

        Positions in the heightfield frame (metres), force in newtons.  Raises
        :class:`DeviceError` when the loop stopped on a device fault (it has zeroed already).
        """
        servo = self.servo
        if not servo.step(t_s, lateness_s):
            raise DeviceError(servo.fault)
        tick = servo.last_tick
        state = self.tap.last_state
        scene = self.scene
        device = scene.to_heightfield(state.position_m) if state is not None else np.full(3, np.nan)
        proxy = tick.proxy
        proxy_hf = scene.to_heightfield((proxy.x, proxy.y, proxy.z)) if proxy.contact else device
        return (device, proxy_hf, np.asarray(tick.force_n), 1.0 if proxy.contact else 0.0,
                1.0 if servo.safety.engaged else 0.0)

    @property
    def finished(self) -> bool:
        """Whether the device says its stroke is over (scripted ``sim:`` devices)."""
        return self.tap is not None and self.tap.finished

    # -- live controls -------------------------------------------------------------------------
    def parameters(self) -> dict[str, float]:
        """The parameters in force, as the live state's fields."""
        return {"stiffness_n_per_m": self._render.stiffness_n_per_m, "friction": self._render.mu_kinetic,
                "height_gain": self.height_gain}

    def set_parameter(self, name: str, value: float) -> None:
        """Apply a change between ticks (see the module docstring); ``ValueError`` if refused.

        ``value`` was checked where it was sent (:meth:`ServoProcess.set_parameter`: finite,
        >= 0); the placement and the contact parameters refuse what they cannot take.
        """
        value = float(value)
        t_s = self.servo.last_tick.t_s  # the tick after which the change takes effect
        if name == "stiffness_n_per_m":
            k = min(max(value, 1.0), self.tap.info.max_stiffness_n_per_m)
            self._update_render(stiffness_n_per_m=k)
        elif name == "friction":
            self._update_render(**self._friction_fields(value))
        elif name == "height_gain":
            old = self.height_gain
            self.height_gain = value
            try:
                self.place(self.info)
            except ValueError:
                self.height_gain = old
                self.place(self.info)
                raise
            self._make_servo()
        else:
            raise ValueError(f"unknown parameter {name!r}")
        self.recorder.metadata["parameter_changes"].append(
            {"t_s": t_s, "name": name, "value": self.parameters()[name]})
        self._note_parameters()

    def save_trace(self, out_dir: str | Path) -> Path:
        """Save the session's trace (``trace.npz``, ``trace.csv``) in ``out_dir``; returns the .npz."""
        if self.servo is not None:
            self.servo.note_events()
        trace = self.recorder.trace()
        npz, _csv = save_trace(trace, out_dir)
        return Path(npz)

"""Termination signals end a session safely and visibly: force zeroed, device closed, exit 128 + N.

Python turns SIGINT (Ctrl-C) into ``KeyboardInterrupt``, which every haptic path already
handles: the servo loop's ``finally`` commands zero force, ``with device`` closes the device,
``palpate --sim`` saves the trace recorded so far, the viewer stops its servo process.  The
default action of SIGTERM (what ``kill``, ``timeout`` and supervisors send) and SIGHUP (the
terminal went away) is different: the process ends *at once*, no ``finally`` runs, so a device
keeps its last force (until its firmware's keep-alive, where it has one), the trace and the
summary are lost and a viewer session's shared memory leaks.

:func:`signals_end_session` (installed by the ``palpate`` command's ``main`` around every
command) turns them into :class:`SessionSignal`, a ``KeyboardInterrupt`` subclass, so they take
exactly the Ctrl-C path; :func:`exit_status` gives the command's status, ``128 + N`` as a shell
reports a death by that signal: 130 for SIGINT, 143 for SIGTERM, 129 for SIGHUP.  A supervising
script can tell a finished session (0), a fault (1), a user error (2) and a stop by a signal.

* A second signal while the first one's shutdown runs is ignored - SIGINT included, whichever of
  the three came first - so a supervisor that sends SIGTERM twice, or a Ctrl-C on top of a
  SIGTERM, cannot cut the zeroing short; SIGKILL still ends everything (then the parent's
  :meth:`palpation.realtime.ServoProcess.zero_after_crash` and the firmware keep-alive guard).
* A signal that is ignored when the command starts (``nohup``'s SIGHUP) stays ignored, and
  handlers someone else installed are left alone.
* The servo process of ``palpate view`` handles the same signals itself (a stop request after
  the current tick, :mod:`palpation.realtime`); its :attr:`~palpation.realtime.ServoResult.stop_signal`
  makes the viewer's command end with the same status.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from typing import Iterator

__all__ = ["SessionSignal", "STOP_SIGNALS", "exit_status", "signal_number", "signals_end_session"]

#: Signals turned into :class:`SessionSignal` (SIGINT is Python's own ``KeyboardInterrupt``).
STOP_SIGNALS: tuple[signal.Signals, ...] = tuple(
    getattr(signal, name) for name in ("SIGTERM", "SIGHUP") if hasattr(signal, name))


class SessionSignal(KeyboardInterrupt):
    """A session stopped by the signal ``signum`` (handled as Ctrl-C is; see the module docstring)."""

    def __init__(self, signum: int) -> None:
        self.signum = int(signum)
        super().__init__(signal.Signals(self.signum).name)

    @property
    def name(self) -> str:
        """The signal's name, e.g. ``"SIGTERM"``."""
        return signal.Signals(self.signum).name


def exit_status(exc: BaseException) -> int:
    """The exit status of a command ended by ``exc``: ``128 +`` its signal (a plain
    ``KeyboardInterrupt`` is SIGINT: 130)."""
    return 128 + int(getattr(exc, "signum", signal.SIGINT))


def signal_number(name: str) -> int | None:
    """The number of the signal called ``name`` (``"SIGTERM"`` -> 15), ``None`` for any other text."""
    if not name.startswith("SIG") or name.startswith("SIG_"):
        return None
    member = getattr(signal.Signals, name, None)
    return None if member is None else int(member)


@contextlib.contextmanager
def signals_end_session(signums: tuple[int, ...] = STOP_SIGNALS) -> Iterator[None]:
    """While inside, each of ``signums`` raises :class:`SessionSignal` in the main thread (once;
    later deliveries are ignored so the shutdown completes).  Only signals at their default
    action are taken over; the previous handlers come back on exit.  Outside the main thread
    (where Python cannot set handlers) it does nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    raised = []

    def handler(signum: int, _frame: object) -> None:
        if raised:  # the first one's shutdown (zeroing, closing, saving) is running: let it finish
            return
        raised.append(signum)
        if signum == signal.SIGINT:
            raise KeyboardInterrupt  # Ctrl-C as Python raises it (exit status 130)
        raise SessionSignal(signum)

    previous = {}
    for signum in signums:
        if signal.getsignal(signum) == signal.SIG_DFL:
            previous[signum] = signal.signal(signum, handler)
    # Ctrl-C shares the "first signal wins" rule, so that a SIGTERM during a Ctrl-C's shutdown (or
    # a Ctrl-C during a SIGTERM's) cannot cut the zeroing short; only Python's own handler is replaced
    if previous and signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        previous[signal.SIGINT] = signal.signal(signal.SIGINT, handler)
    try:
        yield
    finally:
        for signum, old in previous.items():
            signal.signal(signum, old)

"""Haptic palpation of a skin heightfield: scene placement, contact rendering, 1 kHz servo loop,
force traces, the viewer and the ``palpate`` command.  Uses ``depth`` and ``devices``."""

"""Device emulators that speak the real wire protocols over the real transports' interfaces.

* :func:`devices.emulators.diy.diy_emulator` - DIY firmware (``devices/PROTOCOL.md``) on a pty;
* :func:`devices.emulators.inverse3.inverse3_emulator` - Haply Inverse3 firmware on a pty;
* :class:`devices.emulators.hid.EmulatedHidBackend` - a raw-HID device behind hidapi's calls.

All share :mod:`devices.emulators.firmware` (mechanism, force, watchdog, fault knobs).
``python -m devices.emulators diy|inverse3 [--link PATH]`` runs one in the foreground so that
``palpate --device serial:PATH?protocol=...`` can be tried without hardware.
"""

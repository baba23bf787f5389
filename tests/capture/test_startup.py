"""MediaPipe's start-up notices are held back and every other line on stderr still shows."""

from __future__ import annotations

import os
import sys

from handkit.capture.backends.mediapipe_hands import STARTUP_NOISE, quiet_startup


def test_quiet_startup_hides_the_known_notices_and_passes_everything_else(capfd):
    with quiet_startup():
        os.write(2, f"W0000 00:00:1.0 123 {STARTUP_NOISE[3]}:114] Feedback manager requires ...\n".encode())
        os.write(2, b"AttributeError: 'MessageFactory' object has no attribute 'GetPrototype'\n")
        os.write(2, b"E0000 something really failed\n")  # from C++: kept
        print("a Python warning", file=sys.stderr)  # through sys.stderr: kept
    assert sorted(capfd.readouterr().err.splitlines()) == ["E0000 something really failed", "a Python warning"]
    print("after", file=sys.stderr)  # stderr is restored
    assert capfd.readouterr().err == "after\n"

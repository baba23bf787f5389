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


def test_the_shipped_onnx_models_capture_without_importing_torch():
    """The handkit backend on exported graphs is NumPy + ONNX Runtime end to end (a photo's capture
    starts in about 3 s instead of 10: torch, timm and albumentations are not imported)."""
    import subprocess

    code = ("import sys, numpy as np\n"
            "from handkit.capture.backends import create_backend\n"
            "from handkit.capture.types import Frame\n"
            "from handkit.pretrained import default_path\n"
            "nets = create_backend('handkit', detector=default_path('detector'), pose=default_path('pose'))\n"
            "nets.detect(Frame(0, 0.0, np.full((96, 128, 3), 90, np.uint8)))\n"
            "nets.pose.estimate(np.full((96, 128, 3), 90, np.uint8), np.array([[10.0, 10.0, 60.0, 70.0]]), ['left'])\n"
            "print(sorted(m for m in ('torch', 'timm', 'albumentations', 'lightning') if m in sys.modules))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip().splitlines()[-1] == "[]"

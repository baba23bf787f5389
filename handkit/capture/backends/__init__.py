"""Capture backends, one file each, registered by name: ``handkit`` (the project's detector +
3DHandPoseNet [+ HandClasNet]) and ``mediapipe`` (the pretrained MediaPipe Hands models, an
optional extra imported only when the backend is built)."""

from handkit.capture.backends import handkit_nets, mediapipe_hands  # noqa: F401  (registers them)
from handkit.capture.backends._registry import CaptureBackend, create_backend, list_backends, register_backend

__all__ = ["CaptureBackend", "create_backend", "list_backends", "register_backend"]

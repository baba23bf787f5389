"""Motion capture: frames from a source -> a backend's per-hand detections -> tracked, filtered
per-hand records (the stream teleop reads).

- :mod:`~handkit.capture.types`: ``Frame`` (one RGB[-D] image with its time and intrinsics) and
  ``HandDetection`` (what a backend returns per hand).
- :mod:`~handkit.capture.sources`: image files / folders, videos, webcams, unified-format datasets, RealSense bags.
- :mod:`~handkit.capture.backends`: the registry of backends (``handkit`` networks, ``mediapipe``).
- :mod:`~handkit.capture.wrist`: the absolute 3D wrist from depth or from K and the hand's size.
- :mod:`~handkit.capture.tracking`, :mod:`~handkit.capture.filters`: one track per side, One Euro filtering.
- :mod:`~handkit.capture.pipeline`: the chain, frame by frame; :mod:`~handkit.capture.annotate`: the annotated video.
- :mod:`~handkit.capture.records`: the versioned per-hand record stream (JSON Lines).
"""

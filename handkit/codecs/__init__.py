"""Target codecs: one module per target kind, its ``encode`` (geometry -> training target) beside
its ``decode`` (network output -> geometry).

- :mod:`handkit.codecs.heatmap`: keypoint Gaussian heatmaps and (windowed) soft-argmax, for the
  3DHandPoseNet hand joints (SPEC §4) and the DuHandLocNet body keypoints (SPEC §2).
- :mod:`handkit.codecs.centernet`: CenterNet centre / corner heatmaps, sizes and offsets, and the
  max-pool peak decoding (SPEC §2).

One layer encodes: datasets return geometry (boxes and keypoints in input px, joints in mm) and
the task's LightningModule encodes each batch on its device with these functions; models decode
their outputs with the same module. Nothing else re-implements a target.

Pixel convention: 0-based, pixel centres at integer coordinates (see each module for its grid).
"""

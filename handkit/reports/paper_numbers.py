"""The papers' reported figures (SPEC §7): the "paper" rows of the comparison tables.

These are the published numbers, kept as references to compare against; handkit's own numbers
always come from metrics files.
"""

#: Paper A, Fig. 9: 3D PCK on FreiHAND of the 3DHandPoseNet ablation (AUC over 20-50 mm).
POSE3D_ABLATION_FIG9: dict[str, float] = {
    "pose3d_baseline": 0.893,
    "pose3d_cascade": 0.929,
    "pose3d_bone": 0.938,
    "pose3d_full": 0.955,
}
POSE3D_ABLATION_LABELS: dict[str, str] = {
    "pose3d_baseline": "baseline (2 HG + res + 2 FC)",
    "pose3d_cascade": "+cascade",
    "pose3d_bone": "+bone loss",
    "pose3d_full": "3DHandPoseNet (cascade + bone)",
}

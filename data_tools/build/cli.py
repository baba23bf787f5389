"""``handkit-data build-3mhand`` / ``build-dualhands``: the argparse side of :mod:`data_tools.build.builder`."""

from __future__ import annotations

import argparse
from pathlib import Path

from rich.console import Console


def _backend(args: argparse.Namespace):
    """(backend, its provenance name) from the proposal flags, or (None, None)."""
    from handkit.capture.backends import create_backend

    if args.backend is None:
        if args.detector or args.pose or args.classifier:
            raise ValueError("--detector / --pose / --classifier need --backend handkit (or mediapipe for --classifier)")
        return None, None
    if args.backend == "handkit":  # the models that ship with handkit where no file is given
        from handkit.pretrained import default_path

        # your own detector alone proposes boxes, sides and scores (add --pose for keypoints); without
        # one, the shipped detector and pose net propose both
        detector = args.detector or default_path("detector")
        pose = args.pose or (None if args.detector else default_path("pose"))
        backend = create_backend("handkit", detector=detector, pose=pose, classifier=args.classifier)
        return backend, f"handkit:{Path(detector).name}"
    backend = create_backend("mediapipe", classifier=args.classifier, static_image_mode=True)
    return backend, "mediapipe"


def _build(args: argparse.Namespace, console: Console) -> int:
    from data_tools.build.builder import build_dataset

    backend, source = _backend(args)
    body_pose = None
    if args.body_pose == "mediapipe":
        from handkit.capture.body_pose import MediaPipeBodyPose

        body_pose = MediaPipeBodyPose()
    summary = build_dataset(args.sessions, args.out, args.kind, classes=args.classes, backend=backend,
                            backend_source=source, test_subjects=args.test_subjects or (),
                            val_subjects=args.val_subjects or (), strict=args.strict, body_pose=body_pose,
                            fk_ratio=args.fk_ratio, force=args.force)
    kept = sum(s["kept"] for s in summary["sessions"].values())
    left = {n: s["left_out"] for n, s in summary["sessions"].items() if s["left_out"]}
    console.print(f"wrote {args.out}: {kept} frames, {summary['hands_proposed']} proposed hands, "
                  f"{summary['bodies']} bodies, splits "
                  f"{summary['splits']}, {summary['warnings']} check warnings"
                  + (f"; frames left out (session_report.md): {left}" if left else ""))
    return 0


def add_build_commands(sub: argparse._SubParsersAction) -> None:
    """Add build-3mhand and build-dualhands to ``handkit-data``'s subparsers."""
    helps = {"3mhand": "RGB-D sessions with a gesture per sheet range -> a 3MHand-style dataset (split by subject)",
             "dualhands": "RGB sessions with the people per sheet range -> a DualHands-style dataset "
                          "(left / right box per person, 1:1 train / val by frame)"}
    for kind, what in helps.items():
        p = sub.add_parser(f"build-{kind}", help=what)
        p.add_argument("sessions", nargs="+", metavar="SESSION", help="recording session folders "
                       "(layout: data_tools/build/session.py)")
        p.add_argument("--out", required=True, help="dataset folder to write")
        p.add_argument("--classes", default=None, help="gesture class set of the sheets (3mhand: required, e.g. "
                       "paper_b33, fingerspelling24, table2, synth_presets)")
        p.add_argument("--backend", choices=("handkit", "mediapipe"), default=None,
                       help="propose hands with this capture backend (default: none, frames only)")
        p.add_argument("--detector", help="handkit backend: detection checkpoint or ONNX file (default: the "
                       "detector that ships with handkit, handkit/pretrained/)")
        p.add_argument("--pose", help="handkit backend: 3DHandPoseNet checkpoint or ONNX file (default: the shipped "
                       "pose model when --detector is not given either; with --detector alone the proposals are "
                       "boxes, sides and scores)")
        p.add_argument("--classifier", help="HandClasNet checkpoint or ONNX file (gesture proposals)")
        p.add_argument("--body-pose", choices=("mediapipe",), default=None,
                       help="estimate each frame's upper body (MediaPipe Pose) into the bodies table; proposed "
                            "hands then take their sides from it (the body-side rule, SPEC §2)")
        p.add_argument("--fk-ratio", type=float, default=0.3, help="r of the body FK hand point "
                       "P_wrist + r (P_wrist - P_elbow) for the body-side rule (handkit-data fit-fk-ratio fits it)")
        if kind == "3mhand":
            p.add_argument("--test-subjects", nargs="*", help="subjects of the test split")
            p.add_argument("--val-subjects", nargs="*", help="subjects of the validation split")
        p.add_argument("--strict", action="store_true", help="refuse the build on any frame error instead of "
                       "leaving those frames out")
        p.add_argument("--force", action="store_true", help="replace --out even if no handkit tool wrote it")
        p.set_defaults(func=_build, kind=kind, test_subjects=None, val_subjects=None)

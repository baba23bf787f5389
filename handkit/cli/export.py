"""``handkit-export``: write a detector, a 3DHandPoseNet or a HandClasNet as ONNX, its preprocessing as metadata.

    handkit-export ckpt_path=runs/train/<run>/checkpoints/last.ckpt            # -> last.onnx beside it
    handkit-export experiment=det_handdetnet preset=cpu --out handdetnet.onnx   # random weights
    handkit-export experiment=cls_handclasnet preset=cpu                        # a classifier
The positional arguments are Hydra overrides of ``conf/train.yaml`` (composed with Hydra's compose
API; the export options are flags). With ``ckpt_path=...`` the network is rebuilt from the run's
saved ``config.yaml`` (in a folder above the checkpoint) and loaded with the checkpoint's
``model.*`` weights. The model type picks the graph: a detector's has its max-pool peak decoding,
its metadata the class names and the run's RGB-D fusion (``data.fusion``, ``d_min``, ``d_max``,
``invalid_depth``); a 3DHandPoseNet's outputs its normalised joints and last heatmaps, its
metadata the run's ``data.crop_enlarge``, ``data.scale_bone`` and ``data.canonical_side``; a
HandClasNet classifier's (two streams or one) has its product fusion, its inputs are its streams
(``rgb``, ``depth``) at the model's input size, its metadata the run's ``data.classes``,
``data.margin_px`` and ``data.gate_mm``. Every graph also records its input size, layout, channels
and normalisation and what its outputs hold, versioned (:mod:`handkit.onnx_metadata`); the capture
chain (``backends.handkit.*``) loads each of them with those settings.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import hydra

from handkit.config import compose_config, register_resolvers
from handkit.outputs import OutputError, exit_cleanly_on_sigterm

register_resolvers()

DEFAULT_K = 100


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="handkit-export", description=__doc__.splitlines()[0])
    parser.add_argument("overrides", nargs="*",
                        help="ckpt_path=PATH, or train-config overrides (experiment=... preset=...)")
    parser.add_argument("--out", type=Path,
                        help="ONNX file (default: the checkpoint's name with .onnx, or <model>.onnx)")
    parser.add_argument("--input-size", type=int,
                        help="square input side, a multiple of 32 (default: the model's input_size; a classifier "
                             "takes only its own)")
    parser.add_argument("--k", type=int, help=f"detections kept per image (default: {DEFAULT_K}; detectors only)")
    parser.add_argument("--opset", type=int, default=17, help="ONNX opset (default: 17)")
    parser.add_argument("--force", action="store_true", help="overwrite --out even if no handkit tool wrote it")
    exit_cleanly_on_sigterm()
    args = parser.parse_args(argv)
    # torch and the networks: imported once the arguments parse (--help answers at once)
    from handkit.capture.classifier import classifier_settings
    from handkit.checkpoints import load_run_network
    from handkit.data.fusion import fusion_from_settings
    from handkit.export import POSE_CROP_SETTINGS, export_classifier_onnx, export_onnx, export_pose_onnx
    from handkit.models.handclasnet import HandClasNet
    from handkit.models.pose3dnet import Pose3DNet

    ckpt = [o.split("=", 1)[1] for o in args.overrides if o.startswith("ckpt_path=")]
    if args.k is not None and args.k < 1:
        parser.error(f"--k must be >= 1, got {args.k}")
    if ckpt:
        if len(args.overrides) > 1:
            parser.error(f"ckpt_path= takes no other overrides (the run's config.yaml defines the model), "
                         f"got {args.overrides}")
        model, run = load_run_network(Path(ckpt[0]))
        data, where = run.get("data") or {}, f"ckpt_path: {ckpt[0]} (run config.yaml)"
        out = args.out or Path(ckpt[0]).with_suffix(".onnx")
    else:
        cfg = compose_config("train", args.overrides)
        model = hydra.utils.instantiate(cfg.model, _convert_="all")
        data, where = cfg.data, f"train config {args.overrides}"
        out = args.out or Path(f"{type(model).__name__.lower()}.onnx")
    try:
        if isinstance(model, HandClasNet):
            if args.k is not None:
                parser.error("--k applies to detectors only; this model is a HandClasNet gesture classifier")
            try:
                settings = classifier_settings(data, model.num_classes, where)
                path = export_classifier_onnx(model, out, input_size=args.input_size, opset=args.opset, inputs=ckpt,
                                              force=args.force, **settings)
            except ValueError as e:
                parser.error(str(e))
        elif isinstance(model, Pose3DNet):
            if args.k is not None:
                parser.error("--k applies to detectors only; this model is a 3DHandPoseNet")
            if args.input_size not in (None, model.input_size):
                parser.error(f"--input-size {args.input_size}: a 3DHandPoseNet exports at its own input_size "
                             f"({model.input_size}, the crop side it was trained on); omit --input-size")
            missing = [k for k in POSE_CROP_SETTINGS if k not in data]
            if missing:
                parser.error(f"{where}: data has no {missing}: not a pose3d run's data config")
            path = export_pose_onnx(model, out, model.input_size, args.opset, inputs=ckpt, force=args.force,
                                    crop={k: data[k] for k in POSE_CROP_SETTINGS})
        else:
            try:
                fusion = fusion_from_settings(data, where)
            except ValueError as e:
                parser.error(str(e))
            path = export_onnx(model, out, args.input_size or model.input_size, args.k or DEFAULT_K, args.opset,
                               inputs=ckpt, force=args.force, fusion=fusion)
    except OutputError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""``handkit-export``: write a detector with its max-pool peak decoding as ONNX.

    handkit-export ckpt_path=runs/train/<run>/checkpoints/last.ckpt            # -> last.onnx beside it
    handkit-export experiment=det_handdetnet preset=cpu --out handdetnet.onnx   # random weights
The positional arguments are Hydra overrides of ``conf/train.yaml`` (composed with Hydra's compose
API; the export options are flags). With ``ckpt_path=...`` the network is rebuilt from the run's
saved ``config.yaml`` (in a folder above the checkpoint) and loaded with the checkpoint's
``model.*`` weights.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from handkit.checkpoints import model_from_checkpoint, model_from_config
from handkit.config import register_resolvers
from handkit.export import export_onnx
from handkit.outputs import OutputError, exit_cleanly_on_sigterm

register_resolvers()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="handkit-export", description=__doc__.splitlines()[0])
    parser.add_argument("overrides", nargs="*",
                        help="ckpt_path=PATH, or train-config overrides (experiment=... preset=...)")
    parser.add_argument("--out", type=Path,
                        help="ONNX file (default: the checkpoint's name with .onnx, or <model>.onnx)")
    parser.add_argument("--input-size", type=int,
                        help="square input side, a multiple of 32 (default: the model's input_size)")
    parser.add_argument("--k", type=int, default=100, help="detections kept per image (default: 100)")
    parser.add_argument("--opset", type=int, default=17, help="ONNX opset (default: 17)")
    parser.add_argument("--force", action="store_true", help="overwrite --out even if no handkit tool wrote it")
    exit_cleanly_on_sigterm()
    args = parser.parse_args(argv)
    ckpt = [o.split("=", 1)[1] for o in args.overrides if o.startswith("ckpt_path=")]
    if args.k < 1:
        parser.error(f"--k must be >= 1, got {args.k}")
    if ckpt:
        if len(args.overrides) > 1:
            parser.error(f"ckpt_path= takes no other overrides (the run's config.yaml defines the model), "
                         f"got {args.overrides}")
        model = model_from_checkpoint(Path(ckpt[0]))
        out = args.out or Path(ckpt[0]).with_suffix(".onnx")
    else:
        model = model_from_config(args.overrides)
        out = args.out or Path(f"{type(model).__name__.lower()}.onnx")
    try:
        path = export_onnx(model, out, args.input_size or model.input_size, args.k, args.opset,
                           inputs=ckpt, force=args.force)
    except OutputError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""``handkit-data``: dataset tools (validate, stats, preview, synth, synth-video, convert, COCO
import / export, fit-fk-ratio, build-3mhand / build-dualhands, the review round trips).

Each subcommand is one ``_add_<name>(subparsers)`` function that declares its arguments and sets
``func`` to the handler ``(args, console) -> exit code``; add a new one to :data:`SUBCOMMANDS`.
"""

from __future__ import annotations

import argparse
import json
import sys
import textwrap
from collections.abc import Sequence

from rich.console import Console

from data_tools.build.cli import add_build_commands
from data_tools.review.cli import add_review_commands
from handkit.outputs import exit_cleanly_on_sigterm

#: Violations printed by ``validate`` before the rest are only counted.
MAX_PRINTED_VIOLATIONS = 50


def _add_force(p: argparse.ArgumentParser,
               text: str = "replace --out even if it is a folder no handkit tool wrote (its contents are deleted)") -> None:
    p.add_argument("--force", action="store_true", help=text)


def _say(console: Console, text: str, style: str | None = None) -> None:
    """Print plain text (no markup, no wrapping) so paths and ``table[sample=...]`` stay intact."""
    console.print(text, style=style, markup=False, highlight=False, soft_wrap=True)


def _validate(args: argparse.Namespace, console: Console) -> int:
    from handkit.data.validate import validate_dataset

    violations = validate_dataset(args.dir, reproj_tol_px=args.tol, check_files=not args.no_files, deep=args.deep)
    if not violations:
        _say(console, f"OK: {args.dir} is a valid handkit dataset")
        return 0
    for v in violations[:MAX_PRINTED_VIOLATIONS]:
        _say(console, str(v), "red")
    hidden = len(violations) - MAX_PRINTED_VIOLATIONS
    more = f" ({hidden} not shown)" if hidden > 0 else ""
    _say(console, f"{len(violations)} violations in {args.dir}{more}", "bold red")
    return 1


def _add_validate(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("validate", help="check a dataset folder against the unified format")
    p.add_argument("dir", help="dataset folder (manifest.json + Parquet tables)")
    p.add_argument("--tol", type=float, default=1.0, help="kp2d vs K kp3d reprojection tolerance, px")
    p.add_argument("--no-files", action="store_true", help="do not open the referenced files")
    p.add_argument("--deep", action="store_true",
                   help="decode every referenced image fully (default: headers only: size, channels, bit depth)")
    p.set_defaults(func=_validate)


def _stats(args: argparse.Namespace, console: Console) -> int:
    from data_tools.stats import dataset_stats, print_stats

    stats = dataset_stats(args.dir)
    if args.json:
        print(json.dumps(stats, indent=2))
    else:
        print_stats(stats, console)
    return 0


def _add_stats(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("stats", help="counts per split, side, gesture; keypoint and depth coverage; boxes")
    p.add_argument("dir", help="dataset folder")
    p.add_argument("--json", action="store_true", help="print the statistics as JSON")
    p.set_defaults(func=_stats)


def _preview(args: argparse.Namespace, console: Console) -> int:
    from data_tools.preview import write_gesture_preview, write_preview

    if args.gestures:
        width, height = write_gesture_preview(
            args.dir, args.out, args.gestures, force=args.force, per_class=args.n, split=args.split,
            seed=args.seed, size=args.size, input_size=args.input_size)
        _say(console, f"wrote {args.out} ({width}x{height})")
        return 0
    width, height = write_preview(
        args.dir, args.out, force=args.force, n=args.n, cols=args.cols, split=args.split, seed=args.seed,
        size=args.size, depth=args.depth,
    )
    _say(console, f"wrote {args.out} ({width}x{height})")
    return 0


def _add_preview(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("preview", help="grid image of samples with boxes, sides and skeletons")
    p.add_argument("dir", help="dataset folder")
    p.add_argument("--out", required=True, help="output image, e.g. grid.png")
    p.add_argument("--n", type=int, default=16, help="number of samples")
    p.add_argument("--cols", type=int, default=4, help="grid columns")
    p.add_argument("--split", default=None, help="only samples of this split")
    p.add_argument("--seed", type=int, default=0, help="sample selection seed")
    p.add_argument("--size", type=int, default=256, help="tile size, px")
    p.add_argument("--depth", action="store_true", help="show the colourised depth beside each image")
    p.add_argument("--gestures", metavar="CLASS_SET", default=None,
                   help="show the gesture classifier's RGB-D crops instead, one row per class of this class set "
                        "(synth_presets, table2, fingerspelling24, paper_b33); --n is then the hands per class")
    p.add_argument("--input-size", type=int, default=112, help="with --gestures: the classifier's crop side, px")
    _add_force(p, "overwrite --out even if no handkit tool wrote it")
    p.set_defaults(func=_preview)


def _synth(args: argparse.Namespace, console: Console) -> int:
    try:
        from handkit.data.synth import generate_dataset
    except ImportError as e:  # the module, or generate_dataset in it, is missing
        if not (e.name or "").startswith("handkit.data.synth"):
            raise
        _say(console, "handkit.data.synth is not available in this installation", "red")
        return 1
    generate_dataset(args.out, args.n, seed=args.seed, kind=args.kind, image_size=args.size,
                     max_tilt_deg=args.max_tilt, renderer=args.renderer, force=args.force)
    _say(console, f"wrote {args.n} synthetic {args.kind} samples to {args.out}")
    return 0


def _add_synth(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("synth", help="generate a synthetic dataset")
    p.add_argument("--out", required=True, help="output dataset folder")
    p.add_argument("--n", type=int, required=True, help="number of samples")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--kind", choices=("crops", "gestures", "scenes"), default="crops",
                   help="hand crops, hand crops with the gesture presets in turn, or full scenes")
    p.add_argument("--size", type=int, default=256, help="image size, px")
    p.add_argument("--max-tilt", type=float, default=None, help="crops, gestures: limit views to palm/back within this tilt, deg (default: any rotation)")
    p.add_argument("--renderer", choices=("capsule", "mesh"), default="capsule",
                   help="capsule: fast flat-shaded capsules; mesh: skinned hand surface, random lights and "
                        "shadows, textured cluttered backgrounds, camera noise / blur / JPEG (realistic training data)")
    _add_force(p)
    p.set_defaults(func=_synth)


def _parse_options(pairs: list[str] | None) -> dict:
    """``["split_rule=random", "test_fraction=0.1"]`` -> ``{"split_rule": "random", "test_fraction": 0.1}``
    (values parsed as JSON when they are JSON, else kept as strings)."""
    options = {}
    for pair in pairs or []:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise ValueError(f"--option expects KEY=VALUE, got {pair!r}")
        try:
            options[key] = json.loads(value)
        except json.JSONDecodeError:
            options[key] = value
    return options


def _convert(args: argparse.Namespace, console: Console) -> int:
    from data_tools.convert import create_converter, run_conversion
    from handkit.data.validate import validate_dataset

    summary = run_conversion(
        create_converter(args.name, **_parse_options(args.option)), args.src, args.out, splits=args.split, on_error=args.on_error,
        shard_size=args.shard_size, force=args.force, allow_empty=args.allow_empty,
    )
    _say(console, str(summary))
    if summary.skipped:
        _say(console, f"skipped records are listed in {summary.out / 'errors.csv'}", "yellow")
    violations = validate_dataset(summary.out)
    for v in violations[:MAX_PRINTED_VIOLATIONS]:
        _say(console, str(v), "red")
    if violations:
        _say(console, f"{len(violations)} violations in the converted dataset", "bold red")
        return 1
    return 0


def _converter_help(name: str) -> tuple[str, str]:
    """(description, epilog) of ``convert NAME --help``: the converter's own summary, source, layout
    and options (class attributes beside its code; defaults read from its ``__init__``)."""
    from data_tools.convert import CONVERTERS, option_defaults

    cls = CONVERTERS[name]
    source = textwrap.fill(cls.source, 100, initial_indent="  ", subsequent_indent="    ", break_on_hyphens=False,
                           break_long_words=False)
    description = (f"{cls.summary}\n\nwhere to get it:\n{source}\n\n"
                   f"expected under --src (exactly the files it reads):\n{textwrap.indent(cls.layout.rstrip(), '  ')}")
    defaults = {k: v if isinstance(v, str) else json.dumps(v) for k, v in option_defaults(name).items()}
    if not defaults:
        return description, "converter options (--option KEY=VALUE): none"
    width = max(len(k) + 1 + len(v) for k, v in defaults.items())
    lines = [textwrap.fill(cls.option_help[k], 100, initial_indent=f"  {f'{k}={v}':<{width}}  ",
                           subsequent_indent=" " * (width + 4)) for k, v in defaults.items()]
    return description, "converter options (--option KEY=VALUE, repeatable; shown with their defaults):\n" + "\n".join(lines)


def _add_convert(sub: argparse._SubParsersAction) -> None:
    from data_tools.convert import CONVERTERS

    width = max(map(len, CONVERTERS)) + 2
    listing = "\n".join(f"  {name:<{width}}{cls.summary}" for name, cls in sorted(CONVERTERS.items()))
    p = sub.add_parser("convert", help="convert a published dataset into the unified format (resumable)",
                       formatter_class=argparse.RawDescriptionHelpFormatter,
                       description="Convert a published dataset, read from its own files, into the unified format.\n"
                                   "handkit-data convert NAME --help: where to get it, the tree --src must hold, "
                                   f"its options.\n\nconverters:\n{listing}")
    names = p.add_subparsers(dest="name", required=True, metavar="NAME", help="the converter (listed above)")
    for name, cls in sorted(CONVERTERS.items()):
        description, epilog = _converter_help(name)
        c = names.add_parser(name, description=description, epilog=epilog,
                             formatter_class=argparse.RawDescriptionHelpFormatter)
        c.add_argument("--src", required=True, help="the dataset's folder as published (the tree above)")
        c.add_argument("--out", required=True, help="output dataset folder")
        c.add_argument("--split", action="append", default=None, choices=cls.splits,
                       help="split to convert (repeatable; default: every split present)")
        c.add_argument("--on-error", choices=("fail", "skip"), default="fail", help="bad records: stop, or skip and list")
        c.add_argument("--shard-size", type=int, default=1000, help="records per resumable shard")
        c.add_argument("--option", action="append", default=None, metavar="KEY=VALUE",
                       help="converter option (repeatable; listed below)")
        c.add_argument("--allow-empty", action="store_true", help="accept a conversion that writes no record")
        _add_force(c)
        c.set_defaults(func=_convert)


def _export_coco(args: argparse.Namespace, console: Console) -> int:
    from data_tools.coco import export_coco

    counts = export_coco(args.dir, args.out, side_mode=args.side_as, force=args.force)
    _say(console, f"wrote {args.out}: {counts['images']} images, {counts['annotations']} hands")
    return 0


def _add_export_coco(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export-coco", help="write COCO keypoint JSON (CVAT, Label Studio, FiftyOne)")
    p.add_argument("dir", help="dataset folder")
    p.add_argument("--out", required=True, help="output .json")
    p.add_argument("--side-as", choices=("category", "attribute"), default="category",
                   help="hand side as the COCO category (left/right/unknown) or as an attribute of 'hand'")
    _add_force(p, "overwrite --out even if no handkit tool wrote it")
    p.set_defaults(func=_export_coco)


def _import_coco(args: argparse.Namespace, console: Console) -> int:
    from data_tools.coco import import_coco

    counts = import_coco(args.json, args.out, image_root=args.image_root, force=args.force)
    _say(console, f"wrote {args.out}: {counts['samples']} samples, {counts['instances']} hands")
    return 0


def _add_import_coco(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("import-coco", help="build a dataset folder from COCO keypoint JSON")
    p.add_argument("json", help="COCO .json (e.g. from export-coco, edited in a labelling tool)")
    p.add_argument("--out", required=True, help="output dataset folder")
    p.add_argument("--image-root", default=None,
                   help="folder the file_name paths are relative to (a relative path is taken from the current "
                        "folder; default: the image root of the dataset it was exported from)")
    _add_force(p)
    p.set_defaults(func=_import_coco)


def _fit_fk_ratio(args: argparse.Namespace, console: Console) -> int:
    from data_tools.fit_fk_ratio import check_fit_output, fit_fk_ratio, report_lines, write_fit

    if args.out is not None:
        check_fit_output(args.out, args.dataset, force=args.force)  # refuse before the work, not after
    fit = fit_fk_ratio(args.dataset, splits=args.split, hand_center=args.hand_center)
    for line in report_lines(fit):
        _say(console, line)
    if args.out is not None:
        _say(console, f"wrote {write_fit(fit, args.out, args.dataset, force=args.force)}")
    return 0


def _add_fit_fk_ratio(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("fit-fk-ratio", help="fit r of the body FK hand point P_wrist + r (P_wrist - P_elbow) "
                       "(model.fk_ratio) on a dataset with bodies and hands")
    p.add_argument("dataset", metavar="DATASET",
                   help="dataset folder with a bodies table (hands linked by body_id)")
    p.add_argument("--split", action="append", default=None, metavar="NAME",
                   help="only hands of this split (repeatable; default: all)")
    p.add_argument("--hand-center", choices=("bbox", "kp2d"), default="bbox",
                   help="hand centre: the box centre, or the mean of the annotated 2D hand joints")
    p.add_argument("--out", default=None, metavar="FILE.json",
                   help="also write the fit as JSON (never inside the dataset folder)")
    _add_force(p, "overwrite --out even if no handkit tool wrote it")
    p.set_defaults(func=_fit_fk_ratio)


def _synth_video(args: argparse.Namespace, console: Console) -> int:
    from data_tools.synth_video import write_synth_video

    done = write_synth_video(args.out, args.seconds, args.size, args.shape, args.gesture, seed=args.seed,
                             truth=args.truth, force=args.force)
    _say(console, f"wrote {done['out']}: {done['frames']} frames of {done['size']}² px at {done['fps']:g} frames/s"
                  + (f", truth {done['truth']}" if done["truth"] else ""))
    return 0


def _add_synth_video(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("synth-video", help="render a synthetic two-hand clip (video + its truth records) "
                       "for handkit-capture")
    p.add_argument("--out", required=True, help="video file (.mp4 or .avi)")
    p.add_argument("--seconds", type=float, default=2.0, help="clip length, s (30 frames/s)")
    p.add_argument("--size", type=int, default=256, help="frame side, px")
    p.add_argument("--shape", default="circle", help="the path both hands trace: circle, square, figure8")
    p.add_argument("--gesture", default="5", help="the hand gesture held (handkit.hand.gestures)")
    p.add_argument("--seed", type=int, default=0, help="background / light / noise seed")
    p.add_argument("--truth", default=None, metavar="FILE.jsonl", help="also write the drawn hands as records")
    _add_force(p, "overwrite --out even if no handkit tool wrote it")
    p.set_defaults(func=_synth_video)


SUBCOMMANDS = (_add_validate, _add_stats, _add_preview, _add_synth, _add_synth_video, _add_convert,
               _add_export_coco, _add_import_coco, _add_fit_fk_ratio, add_build_commands, add_review_commands)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="handkit-data", description="handkit dataset tools")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add in SUBCOMMANDS:
        add(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``handkit-data``; returns the exit code."""
    exit_cleanly_on_sigterm()
    args = build_parser().parse_args(argv)
    console = Console()
    try:
        return args.func(args, console)
    except (OSError, KeyError, ValueError, ImportError) as e:  # OutputError, ConversionError: ValueErrors;
        # ImportError: an optional extra (MediaPipe) is missing, its message says how to install it
        _say(console, f"error: {e}", "red")
        for note in getattr(e, "__notes__", []):
            _say(console, note, "yellow")
        return 2


if __name__ == "__main__":
    sys.exit(main())

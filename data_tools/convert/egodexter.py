"""EgoDexter (Mueller et al., ICCV 2017) -> unified format; evaluation only (split ``test``).

Layout: ``data/<Seq>/{color,depth,color_on_depth}/`` frames, ``data/<Seq>/annotation.txt`` (5 tips
``u, v;`` in depth / color_on_depth px, -1 = missing) and ``data/<Seq>/annotation.txt_3D.txt`` (5 tips
``x, y, z;`` in mm, depth-camera frame, ``0, 0, 0`` (also -0) = missing; trailing ``;``), for Seq in
Desk, Fruits, Kitchen, Rotunda (those present are converted). Tips are moved into the colour frame
by the depth->colour [R|t] (no sign flip) and projected through the colour K. Text parsing, canonical
fill (tips -> joints 4, 8, 12, 16, 20), states and the hand box: see :mod:`data_tools.convert.fingertips`.
One left hand per frame with >= 1 valid tip; a frame without any is a sample with no instances.
A tip with an empty coordinate field (seen in Minimal-Hand's edited files) also counts as missing.

Unverified facts and how they are handled:
- frame names (``color/image_%05d_color.png`` etc.): detected by listing each folder (png, bmp, jpg),
  sorted; frame index = position, annotation line i <-> i-th frame of each folder.
- depth intrinsics: K_depth is left null; the manifest records the median distance between the 2D
  annotations and the 3D tips projected through the assumed SR300 K (``depth_2d_vs_3d_median_px``).
- depth encoding: 16-bit depth PNGs are recorded as ``uint16_mm`` (mm unverified), others ``unknown``.
Raw file values (3D depth frame, 2D depth px) and the color_on_depth path are kept in ``extra``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from data_tools.convert import register_converter
from data_tools.convert.base import ConversionError, Record, image_size
from data_tools.convert.fingertips import (
    BOX_RULE,
    FingertipSequences,
    depth_header,
    median_reprojection_px,
    parse_tips,
    rigid,
    tips_instance,
    tips_json,
)

SEQUENCES = ("Desk", "Fruits", "Kitchen", "Rotunda")
K_COLOR = np.array([[617.173, 0, 315.453], [0, 617.173, 242.259], [0, 0, 1]])
K_DEPTH_ASSUMED = np.array([[475.62, 0, 311.125], [0, 475.62, 245.965], [0, 0, 1]])  # SR300, unverified
T_DEPTH_TO_COLOR = rigid([[1.0000, 0.00090442, -0.0074, 20.2365], [-0.00071933, 0.9997, 0.0248, 1.2846],
                          [0.0075, -0.0248, 0.9997, 5.7360]])
FOLDERS = ("color", "depth", "color_on_depth")


@register_converter
class EgoDexter(FingertipSequences):
    name = "egodexter"
    dataset = "egodexter"
    version = "1"
    sequences = SEQUENCES
    frame_folders = FOLDERS
    summary = "EgoDexter (ICCV 2017): egocentric RGB-D, 5 fingertips in 3D; evaluation only"
    source = "https://handtracker.mpi-inf.mpg.de/projects/OccludedHands/EgoDexter.htm"
    layout = f"""\
<src>/ = EgoDexter/
  data/<Seq>/                       Seq in {', '.join(SEQUENCES)} (those present)
    color/<frame>.png               colour frames; the i-th by sorted name <-> annotation line i
    depth/<frame>.png               (optional) depth frames, paired the same way
    color_on_depth/<frame>.png      (optional) listed only: its path is kept in extra
    annotation.txt                  per line 5 fingertips 'u, v;' (depth px; -1: missing)
    annotation.txt_3D.txt           per line 5 fingertips 'x, y, z;' (mm; 0, 0, 0: missing)
"""

    def _files(self, src: Path, seq: str) -> dict[str, Path]:
        folder = src / "data" / seq
        return {"2D": folder / "annotation.txt", "3D": folder / "annotation.txt_3D.txt"}

    def _tips(self, src: Path, seq: str, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Raw (5, 3) depth-frame mm (NaN = empty field), (5, 2) depth px and the (5,) valid mask of frame i."""
        data, files = self._load(src, seq), self._files(src, seq)
        out = []
        for field, dim in (("3D", 3), ("2D", 2)):
            if i >= len(data[field]):
                raise ConversionError(files[field], str(i), field, f"no line for frame {i} "
                                      f"({len(data[field])} lines)")
            out.append(parse_tips(data[field][i], dim, files[field], str(i), field))
        raw3d, raw2d = out
        empty = np.isnan(raw3d).any(axis=1)
        valid = ~empty & ~(np.abs(np.nan_to_num(raw3d)) < 1e-6).all(axis=1)
        return raw3d, raw2d, valid

    def convert(self, src: Path, item: list) -> Record:
        seq, i = item
        data = self._load(src, seq)
        raw3d, raw2d, valid = self._tips(src, seq, i)
        tips = np.nan_to_num(raw3d) @ T_DEPTH_TO_COLOR[:3, :3].T + T_DEPTH_TO_COLOR[:3, 3]
        image_path = f"data/{seq}/color/{data['color'][i]}"
        width, height = image_size(src / image_path, f"{seq}/{i}")
        paths = {f: f"data/{seq}/{f}/{data[f][i]}" if i < len(data[f]) else None for f in FOLDERS[1:]}
        dw = dh = encoding = None
        if paths["depth"]:
            dw, dh, encoding = depth_header(src / paths["depth"], f"{seq}/{i}")
        sid = f"egodexter/{seq}/{i:05d}"
        extra = {"tips3d_depth_mm": tips_json(raw3d), "tips2d_depth_px": tips_json(raw2d),
                 "color_on_depth_path": paths["color_on_depth"]}
        sample = {
            "sample_id": sid, "dataset": self.dataset, "split": "test", "sequence": seq, "frame_index": i,
            "image_path": image_path, "image_width": width, "image_height": height,
            "depth_path": paths["depth"], "depth_encoding": encoding, "depth_width": dw, "depth_height": dh,
            "K": K_COLOR, "T_depth_to_color": T_DEPTH_TO_COLOR, "extra": json.dumps(extra),
        }
        hand = tips_instance(sid, tips, valid, K_COLOR, width, height, self._files(src, seq)["3D"], str(i))
        return Record(sample, [hand] if hand else [])

    def _depth_k_check(self, src: Path) -> float | None:
        xyz, uv = [], []
        for seq in self._sequences(src):
            for i in range(len(self._load(src, seq)["color"])):
                try:
                    raw3d, raw2d, valid = self._tips(src, seq, i)
                except ConversionError:
                    continue
                valid &= (raw2d != -1).all(axis=1) & ~np.isnan(raw2d).any(axis=1)
                xyz.append(raw3d[valid])
                uv.append(raw2d[valid])
        return median_reprojection_px(xyz, uv, K_DEPTH_ASSUMED)

    def manifest_extra(self, src: Path) -> dict[str, Any]:
        return {
            "sequences": self._sequences(src),
            # frames and annotation lines are paired by position: unequal counts mean a shifted pairing
            "counts": self.counts(src),
            "frames": "sorted listing of data/<Seq>/{color,depth,color_on_depth}, frame index = position",
            "depth_K_assumed_sr300": K_DEPTH_ASSUMED.tolist(),
            "depth_2d_vs_3d_median_px": self._depth_k_check(src),
            "missing_tip": "0, 0, 0 (or an empty field) in annotation.txt_3D.txt -> state 0; -1 in annotation.txt",
            "bbox": BOX_RULE,
        }

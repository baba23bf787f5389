"""Dexter+Object (Sridhar et al., ECCV 2016) -> unified format; evaluation only (split ``test``).

Layout: ``data/<Seq>/{color,depth}/`` frames and ``data/<Seq>/annotations/<Seq>2D.txt`` (5 tips
``u, v`` in depth-image px, 320x240) / ``<Seq>3D.txt`` (5 tips ``x, y, z`` in mm, depth-camera file
frame; invalid tip: z == 32001), for Seq in Grasp1, Grasp2, Occlusion, Pinch, Rigid, Rotate (those
present are converted). The originals are read, not Minimal-Hand's corrected ``my_<Seq>3D.txt``.
Text parsing, canonical fill (tips -> joints 4, 8, 12, 16, 20), states and the hand box: see
:mod:`data_tools.convert.fingertips`. One left hand per frame with >= 1 valid tip; a frame without
any is a sample with no instances.

Unverified facts and how they are handled:
- colour frame names / extension (png or bmp): detected by listing ``color/`` (png, bmp, jpg),
  sorted; frame index = position, annotation line i <-> i-th colour and i-th depth frame.
- the file frame: by default (``flip_xy=True``, Minimal-Hand's reading) x and y are negated, then the
  depth->colour [R|t] is applied; ``flip_xy=False`` applies [R|t] to the values as stored. The manifest
  records, per reading, the median distance between the 2D depth annotations and the 3D tips projected
  through the depth K (``depth_2d_vs_3d_median_px``): the reading that matches is near 0.
- depth encoding: 16-bit depth PNGs are recorded as ``uint16_mm`` (mm unverified), others ``unknown``.
Raw file values (3D file frame, 2D depth px) are kept in ``extra`` per frame.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, ClassVar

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

SEQUENCES = ("Grasp1", "Grasp2", "Occlusion", "Pinch", "Rigid", "Rotate")
INVALID_Z = 32001.0
K_COLOR = np.array([[587.45209, 0, 325], [0, 600.67456, 249], [0, 0, 1]])
K_DEPTH = np.array([[224.502, 0, 160], [0, 230.494, 120], [0, 0, 1]])
T_DEPTH_TO_COLOR = rigid([[0.9999, 0.0034, 0.0161, 19.0473], [-0.0033, 1.0000, -0.0079, -1.8514],
                          [-0.0162, 0.0079, 0.9998, -4.7501]])
FLIP = np.array([-1.0, -1.0, 1.0])


@register_converter
class DexterObject(FingertipSequences):
    name = "dexter_object"
    dataset = "dexter_object"
    version = "1"
    sequences = SEQUENCES
    summary = "Dexter+Object (ECCV 2016): RGB-D, 5 fingertips in 3D, left hands; evaluation only"
    source = "https://handtracker.mpi-inf.mpg.de/projects/RealtimeHO/dexter+object.htm"
    layout = f"""\
<src>/ = dexter+object/
  data/<Seq>/                       Seq in {', '.join(SEQUENCES)} (those present)
    color/<frame>.png|bmp|jpg       colour frames; the i-th by sorted name <-> annotation line i
    depth/<frame>.png               (optional) depth frames, paired the same way
    annotations/<Seq>2D.txt         per line 5 fingertips u, v (depth px)
    annotations/<Seq>3D.txt         per line 5 fingertips x, y, z (mm; z = 32001: missing)
(calibration/ and Minimal-Hand's my_<Seq>3D.txt are not read)
"""
    option_help: ClassVar[dict[str, str]] = {"flip_xy": "true: negate x, y of the 3D file values before the depth->colour [R|t] "
                              "(Minimal-Hand's reading); false: use them as stored"}

    def __init__(self, flip_xy: bool = True) -> None:
        super().__init__()
        self.flip_xy = flip_xy

    def options(self) -> dict:
        return {"flip_xy": self.flip_xy}

    def _files(self, src: Path, seq: str) -> dict[str, Path]:
        folder = src / "data" / seq / "annotations"
        return {"2D": folder / f"{seq}2D.txt", "3D": folder / f"{seq}3D.txt"}

    def _tips(self, src: Path, seq: str, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Raw (5, 3) file-frame mm and (5, 2) depth px of frame ``i``."""
        data, files = self._load(src, seq), self._files(src, seq)
        out = []
        for field, dim in (("3D", 3), ("2D", 2)):
            if i >= len(data[field]):
                raise ConversionError(files[field], str(i), field, f"no line for frame {i} "
                                      f"({len(data[field])} lines)")
            values = parse_tips(data[field][i], dim, files[field], str(i), field)
            if np.isnan(values).any():
                raise ConversionError(files[field], str(i), field, "empty coordinate field")
            out.append(values)
        return out[0], out[1]

    def convert(self, src: Path, item: list) -> Record:
        seq, i = item
        data = self._load(src, seq)
        raw3d, raw2d = self._tips(src, seq, i)
        valid = raw3d[:, 2] != INVALID_Z
        depth_frame = raw3d * FLIP if self.flip_xy else raw3d
        tips = depth_frame @ T_DEPTH_TO_COLOR[:3, :3].T + T_DEPTH_TO_COLOR[:3, 3]
        image_path = f"data/{seq}/color/{data['color'][i]}"
        width, height = image_size(src / image_path, f"{seq}/{i}")
        depth_path = f"data/{seq}/depth/{data['depth'][i]}" if i < len(data["depth"]) else None
        dw = dh = encoding = None
        if depth_path:
            dw, dh, encoding = depth_header(src / depth_path, f"{seq}/{i}")
        sid = f"dexter_object/{seq}/{i:05d}"
        extra = {"tips3d_file_mm": tips_json(raw3d), "tips2d_depth_px": tips_json(raw2d), "xy_negated": self.flip_xy}
        sample = {
            "sample_id": sid, "dataset": self.dataset, "split": "test", "sequence": seq, "frame_index": i,
            "image_path": image_path, "image_width": width, "image_height": height,
            "depth_path": depth_path, "depth_encoding": encoding, "depth_width": dw, "depth_height": dh,
            "K": K_COLOR, "K_depth": K_DEPTH, "T_depth_to_color": T_DEPTH_TO_COLOR, "extra": json.dumps(extra),
        }
        hand = tips_instance(sid, tips, valid, K_COLOR, width, height, self._files(src, seq)["3D"], str(i))
        return Record(sample, [hand] if hand else [])

    def _reading_check(self, src: Path) -> dict[str, float | None]:
        """Median px between the 2D depth annotations and the valid 3D tips through the depth K, per reading."""
        xyz, uv = [], []
        for seq in self._sequences(src):
            for i in range(len(self._load(src, seq)["color"])):
                try:
                    raw3d, raw2d = self._tips(src, seq, i)
                except ConversionError:
                    continue
                valid = raw3d[:, 2] != INVALID_Z
                xyz.append(raw3d[valid])
                uv.append(raw2d[valid])
        return {"as_stored": median_reprojection_px(xyz, uv, K_DEPTH),
                "x_y_negated": median_reprojection_px([p * FLIP for p in xyz], uv, K_DEPTH)}

    def manifest_extra(self, src: Path) -> dict[str, Any]:
        extensions = sorted({Path(f).suffix for s in self._sequences(src) for f in self._load(src, s)["color"]})
        return {
            "sequences": self._sequences(src),
            # frames and annotation lines are paired by position: unequal counts mean a shifted pairing
            "counts": self.counts(src),
            "color_frames": f"sorted listing of data/<Seq>/color, frame index = position; extensions {extensions}",
            "xy_reading": ("x, y negated, then depth->colour [R|t] (Minimal-Hand; unverified)" if self.flip_xy
                           else "depth->colour [R|t] on the values as stored"),
            "depth_2d_vs_3d_median_px": self._reading_check(src),
            "missing_tip": "z == 32001 in <Seq>3D.txt -> state 0",
            "annotations_3d": "original <Seq>3D.txt (not Minimal-Hand my_<Seq>3D.txt)",
            "bbox": BOX_RULE,
        }

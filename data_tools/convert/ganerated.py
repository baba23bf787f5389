"""GANerated Hands (Mueller et al., CVPR 2018) -> unified format.

``src`` is ``GANeratedHands_Release/``; frames are ``data/{noObject,withObject}/NNNN/FFFF_<suffix>``
with suffixes ``color_composed.png`` (the stored crop), ``crop_params.txt`` (u_off, v_off, s:
uv_crop = s * (uv_full - [u_off, v_off])), ``joint2D.txt`` (21 x (u, v), crop px) and
``joint_pos_global.txt`` (21 x (x, y, z), mm, full-frame camera), each one comma-separated line
(``joint_pos.txt``, the normalized pose, is not read). Frames are found by listing the folders
(any of those files names a frame; frame counts differ between folders). The sample K is the crop
camera K_crop = diag(s, s, 1) · [[1, 0, -u_off], [0, 1, -v_off], [0, 0, 1]] · K_full with
:data:`K_FULL`, so kp2d (the file's joint2D) equals K_crop · kp3d. Joint order is canonical
(identity); every hand is a left hand (``dataset_constant``), visibility unknown (state 3).
Box: extent of the 2D joints clipped to the image (``keypoint_extent``).

There is no official split: every folder is "train" except :attr:`GANerated.val_folders` ("val";
Idein/chainer-hand-pose holds out noObject 0001-0003); set the class attribute to change it.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import numpy as np

from data_tools.convert import register_converter
from data_tools.convert.base import ConversionError, Converter, Record, check_finite, image_size
from handkit.data.schema import STATE_UNKNOWN_VISIBILITY
from handkit.skeleton import NUM_HAND_JOINTS

#: Intrinsics of the 640x480 full frame (GANerated README), px.
K_FULL = np.array([[617.173, 0.0, 315.453], [0.0, 617.173, 242.259], [0.0, 0.0, 1.0]])
GROUPS = ("noObject", "withObject")
FRAME_FILE = re.compile(r"^(\d+)_(color_composed\.png|crop_params\.txt|joint2D\.txt|joint_pos\.txt|joint_pos_global\.txt)$")


def crop_camera(u_off: float, v_off: float, s: float) -> np.ndarray:
    """(3, 3) intrinsics of the crop: diag(s, s, 1) · translate(-u_off, -v_off) · K_FULL."""
    shift = np.array([[1.0, 0.0, -u_off], [0.0, 1.0, -v_off], [0.0, 0.0, 1.0]])
    return np.diag([s, s, 1.0]) @ shift @ K_FULL


@register_converter
class GANerated(Converter):
    name = "ganerated"
    dataset = "ganerated"
    version = "1"
    splits = ("train", "val")
    summary = "GANerated Hands (CVPR 2018): RGB crops, 21 keypoints in 2D + 3D, left hands"
    source = ("https://handtracker.mpi-inf.mpg.de/projects/GANeratedHands/GANeratedDataset.htm : "
              "GANeratedDataset_v3.zip (unzips to GANeratedHands_Release/)")
    layout = """\
<src>/ = GANeratedHands_Release/
  README.txt                        (optional) its sha256 stands for the ~1.3M per-frame files
  data/noObject/<NNNN>/             and data/withObject/<NNNN>/: one folder per sequence
    <FFFF>_color_composed.png       the 256x256 crop (its header gives the size)
    <FFFF>_crop_params.txt          u_off, v_off, s
    <FFFF>_joint2D.txt              21 x (u, v), crop px
    <FFFF>_joint_pos_global.txt     21 x (x, y, z), mm, full-frame camera
(joint_pos.txt is not read; the val split is the folders noObject/0001-0003)
"""
    #: "<group>/<folder>" held out as the "val" split (Idein's choice; GANerated has no official split).
    val_folders: tuple[str, ...] = ("noObject/0001", "noObject/0002", "noObject/0003")

    def options(self) -> dict:
        return {"val_folders": list(self.val_folders)}

    def _folders(self, src: Path) -> list[str]:
        """Sorted "<group>/<folder>" sequence names present under ``src/data``."""
        out = []
        for group in GROUPS:
            root = src / "data" / group
            if root.is_dir():
                out += [f"{group}/{p.name}" for p in sorted(root.iterdir()) if p.is_dir()]
        return out

    def _split(self, sequence: str) -> str:
        return "val" if sequence in self.val_folders else "train"

    def available_splits(self, src: Path) -> list[str]:
        present = {self._split(seq) for seq in self._folders(src)}
        return [s for s in self.splits if s in present]

    def missing_source(self, src: Path, splits) -> str | None:
        if not self._folders(src):
            return "data/noObject/<NNNN>/ or data/withObject/<NNNN>/ (a sequence folder)"
        for split in splits or ():
            if split not in self.available_splits(src):
                if split == "val":
                    return "a val folder: " + " or ".join(f"data/{f}/" for f in self.val_folders)
                return "a train folder: a sequence folder other than the val folders"
        return None

    def annotation_files(self, src: Path) -> list[Path]:
        # ~1.3M per-frame text files: hashing each would swell the manifest; the README stands in.
        return [p for p in [src / "README.txt"] if p.is_file()]

    def items(self, src: Path, splits) -> list[list]:
        out = []
        for seq in self._folders(src):
            if self._split(seq) not in splits:
                continue
            frames = {m.group(1) for p in (src / "data" / seq).iterdir() if (m := FRAME_FILE.match(p.name))}
            out += [[seq, f] for f in sorted(frames)]
        return out

    def _read(self, path: Path, rec: str, field: str, n: int) -> np.ndarray:
        """The ``n`` comma-separated numbers of the one-line text file ``path``."""
        try:
            values = [float(v) for v in path.read_text().replace("\n", ",").split(",") if v.strip()]
        except OSError as e:
            raise ConversionError(path, rec, field, f"unreadable file ({e})") from e
        except UnicodeDecodeError as e:
            raise ConversionError(path, rec, field, f"not UTF-8 text (invalid byte at offset {e.start})") from e
        except ValueError as e:
            raise ConversionError(path, rec, field, f"not comma-separated numbers ({e})") from e
        if len(values) != n:
            raise ConversionError(path, rec, field, f"{len(values)} values, expected {n}")
        return check_finite(values, path, rec, field)

    def convert(self, src: Path, item: list) -> Record:
        seq, frame = item
        rec = f"{seq}/{frame}"
        base = f"data/{seq}/{frame}_"
        u_off, v_off, s = self._read(src / f"{base}crop_params.txt", rec, "crop_params", 3)
        if s <= 0:
            raise ConversionError(src / f"{base}crop_params.txt", rec, "crop_params", f"scale {s} <= 0")
        kp2d = self._read(src / f"{base}joint2D.txt", rec, "joint2D", 2 * NUM_HAND_JOINTS).reshape(-1, 2)
        kp3d = self._read(src / f"{base}joint_pos_global.txt", rec, "joint_pos_global", 3 * NUM_HAND_JOINTS)
        kp3d = kp3d.reshape(-1, 3)
        if (kp3d[:, 2] <= 0).any():
            raise ConversionError(src / f"{base}joint_pos_global.txt", rec, "joint_pos_global",
                                  "joint behind the camera (z <= 0)")
        image_path = f"{base}color_composed.png"
        width, height = image_size(src / image_path, rec)
        lo = np.clip(kp2d.min(0), 0, [width, height])
        hi = np.clip(kp2d.max(0), 0, [width, height])
        sample_id = f"ganerated/{seq}/{frame}"
        sample = {
            "sample_id": sample_id, "dataset": self.dataset, "split": self._split(seq), "sequence": seq,
            "frame_index": int(frame), "image_path": image_path, "image_width": width, "image_height": height,
            "K": crop_camera(u_off, v_off, s), "extra": json.dumps({"crop_params": [u_off, v_off, s]}),
        }
        state = np.full(NUM_HAND_JOINTS, STATE_UNKNOWN_VISIBILITY, np.uint8)
        hand = {
            "sample_id": sample_id, "instance_id": 0, "hand_side": "left", "side_source": "dataset_constant",
            "bbox_xyxy": np.concatenate([lo, hi]), "bbox_source": "keypoint_extent",
            "kp2d": kp2d, "kp2d_state": state, "kp3d": kp3d, "kp3d_state": state, "kp3d_frame": "color_camera",
        }
        return Record(sample, [hand])

    def manifest_extra(self, src: Path) -> dict[str, Any]:
        return {"val_folders": list(self.val_folders), "K_full": K_FULL.tolist(),
                "K": "crop camera: diag(s, s, 1) @ [[1, 0, -u_off], [0, 1, -v_off], [0, 0, 1]] @ K_full",
                "annotation_files": "per-frame text files, not hashed (about 1.3M files)"}

"""ASL Finger Spelling "fingerspelling5" (Pugeault & Bowden 2011) -> unified format.

Layout: ``dataset5/<subject>/<letter>/color_<k>_<nnnn>.png`` with ``depth_<k>_<nnnn>.png`` beside it
(depth = colour file name with "color" -> "depth"), subjects A-E, 24 lowercase letters (no j, z).
``src`` may be the folder holding ``dataset5`` or ``dataset5`` itself. Labels come from the folder
names only: gesture = letter (vocabulary ``asl_fingerspelling_24``), sequence = subject; no boxes or
keypoints, so no instances. Splits are subject-based: ``test`` = :attr:`TEST_SUBJECTS` (E), ``train`` =
the others. Every ``color*.png`` in a letter folder is a sample; ``extra`` holds ``k`` and ``nnnn`` from a
``color_<k>_<nnnn>.png`` name (meaning unverified; null for other names) and the compact label index
(a-i -> 0-8, k-y -> 9-23).
Depth encoding (unverified): read from the PNG header -- 16-bit -> ``uint16_mm`` (millimetres
unverified), anything else ``unknown``; a missing depth file leaves depth_path null.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

from data_tools.convert import register_converter
from data_tools.convert.base import Converter, Record, image_size
from data_tools.convert.fingertips import depth_header
from handkit.hand.gestures import ASL_STATIC_LETTERS

SUBJECTS = ("A", "B", "C", "D", "E")
LETTERS = ASL_STATIC_LETTERS
GESTURE_VOCAB = "asl_fingerspelling_24"
NAME = re.compile(r"color_(\d+)_(\d+)\.png")


@register_converter
class Fingerspelling5(Converter):
    name = "fingerspelling5"
    dataset = "fingerspelling5"
    version = "1"
    splits = ("train", "test")
    TEST_SUBJECTS: tuple[str, ...] = ("E",)
    summary = "ASL fingerspelling5 (2011): RGB-D crops, 24 letters, 5 subjects; labels only"
    source = ("https://empslocal.ex.ac.uk/people/staff/np331/index.php?section=FingerSpellingDataset : "
              "fingerspelling5.tar.bz2 (unpacks to dataset5/)")
    layout = f"""\
<src>/dataset5/                     (or --src is dataset5/ itself)
  <subject>/<letter>/               subjects {', '.join(SUBJECTS)} ({', '.join(TEST_SUBJECTS)} -> split test, the others train);
                                    letters {''.join(LETTERS)} (no j, z); labels come from these names
    color_<k>_<nnnn>.png            every color*.png is a sample (its header gives the size)
    depth_<k>_<nnnn>.png            (optional) its depth: the colour name with color -> depth
"""

    def options(self) -> dict:
        return {"test_subjects": list(self.TEST_SUBJECTS)}

    def _root(self, src: Path) -> str:
        """Path prefix of the subject folders relative to ``src``."""
        return "dataset5/" if (src / "dataset5").is_dir() else ""

    def _split(self, subject: str) -> str:
        return "test" if subject in self.TEST_SUBJECTS else "train"

    def _subjects(self, src: Path) -> list[str]:
        return [s for s in SUBJECTS if (src / self._root(src) / s).is_dir()]

    def available_splits(self, src: Path) -> list[str]:
        present = {self._split(s) for s in self._subjects(src)}
        return [s for s in self.splits if s in present]

    def missing_source(self, src: Path, splits) -> str | None:
        if not self._subjects(src):
            return f"dataset5/<subject>/ for any subject of {', '.join(SUBJECTS)}"
        for split in splits or ():
            if split not in self.available_splits(src):
                wanted = [s for s in SUBJECTS if self._split(s) == split]
                return f"a {split} subject folder: " + " or ".join(f"{self._root(src)}{s}/" for s in wanted)
        return None

    def annotation_files(self, src: Path) -> list[Path]:
        return []  # labels come from the folder names

    def items(self, src: Path, splits) -> list[str]:
        root = self._root(src)
        out = []
        for subject in self._subjects(src):
            if self._split(subject) not in splits:
                continue
            for letter in LETTERS:
                folder = src / root / subject / letter
                if folder.is_dir():
                    names = sorted(p.name for p in folder.iterdir() if p.name.startswith("color")
                                   and p.suffix == ".png")
                    out += [f"{root}{subject}/{letter}/{n}" for n in names]
        return out

    def convert(self, src: Path, item: str) -> Record:
        subject, letter, fname = item.split("/")[-3:]
        width, height = image_size(src / item, item)
        match = NAME.fullmatch(fname)
        depth_path = item[: -len(fname)] + fname.replace("color", "depth")
        dw = dh = encoding = None
        if (src / depth_path).is_file():
            dw, dh, encoding = depth_header(src / depth_path, item)
        else:
            depth_path = None
        k, n = (int(g) for g in match.groups()) if match else (None, None)
        extra = {"k": k, "nnnn": n, "label_index": LETTERS.index(letter)}
        sample = {
            "sample_id": f"fingerspelling5/{subject}/{letter}/{fname[:-4]}", "dataset": self.dataset,
            "split": self._split(subject), "sequence": subject, "frame_index": None,
            "image_path": item, "image_width": width, "image_height": height,
            "depth_path": depth_path, "depth_encoding": encoding, "depth_width": dw, "depth_height": dh,
            "gesture": letter, "gesture_vocab": GESTURE_VOCAB, "extra": json.dumps(extra),
        }
        return Record(sample, [])

    def manifest_extra(self, src: Path) -> dict[str, Any]:
        return {"gesture_vocab": {GESTURE_VOCAB: list(LETTERS)}, "test_subjects": list(self.TEST_SUBJECTS),
                "subjects": self._subjects(src), "label_index": "a-i -> 0-8, k-y -> 9-23 (skips j)"}

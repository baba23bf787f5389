"""handkit's own small pretrained networks, shipped inside the package (nothing is downloaded).

Each model is an ``handkit-export`` ONNX graph ``<name>.onnx`` with its model card ``<name>.md``
(data, command, steps, time, metrics, licence, sha256) beside it; ``index.json`` lists the
shipped files and their sha256. They are trained on the project's own synthetic data only
(``make pretrained`` rebuilds them from a fresh clone). :func:`pretrained_path` returns a model's
file after checking its sha256, so a corrupt or hand-replaced file is refused, not run.
"""

from __future__ import annotations

import functools
import hashlib
import json
from pathlib import Path

PRETRAINED_DIR = Path(__file__).resolve().parent
#: The shipped roles and their file stems.
MODELS = {
    "detector": "hand_detector",      # two-class (left / right) CenterNet on whole images
    "pose": "hand_pose3d",            # 3DHandPoseNet on hand crops
    "classifier": "gesture_classifier",  # HandClasNet (RGB-D) on the 12 synthetic presets
}


def sha256_file(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


@functools.cache
def _index() -> dict:
    path = PRETRAINED_DIR / "index.json"
    if not path.is_file():
        return {}
    return json.loads(path.read_text())


def default_path(role: str) -> str:
    """``${handkit_pretrained:role}``: where the shipped model of ``role`` lies (unchecked; the
    loaders check it with :func:`check_if_pretrained` when they open it)."""
    if role not in MODELS:
        raise ValueError(f"pretrained model role must be one of {sorted(MODELS)}, got {role!r}")
    return str(PRETRAINED_DIR / f"{MODELS[role]}.onnx")


def check_if_pretrained(path: str | Path) -> None:
    """When ``path`` is a shipped model's file, check it is there and intact (:func:`pretrained_path`)."""
    p = Path(path).resolve()
    if p.parent == PRETRAINED_DIR:
        roles = [r for r, stem in MODELS.items() if p.name == f"{stem}.onnx"]
        if roles:
            pretrained_path(roles[0])


def pretrained_path(role: str) -> str:
    """The shipped ONNX file of ``role`` (one of :data:`MODELS`), sha256-checked -> its path.

    FileNotFoundError (naming ``make pretrained``) when this installation ships none;
    ValueError when the file's sha256 differs from ``index.json``."""
    if role not in MODELS:
        raise ValueError(f"pretrained model role must be one of {sorted(MODELS)}, got {role!r}")
    name = f"{MODELS[role]}.onnx"
    path = PRETRAINED_DIR / name
    entry = _index().get(name)
    if entry is None or not path.is_file():
        raise FileNotFoundError(
            f"no shipped pretrained {role} ({path}): this installation has none; rebuild them with "
            "`make pretrained`, or pass a checkpoint / .onnx of your own")
    digest = sha256_file(path)
    if digest != entry["sha256"]:
        raise ValueError(f"{path}: sha256 {digest} differs from {PRETRAINED_DIR / 'index.json'} "
                         f"({entry['sha256']}): the file was changed or is corrupt; rebuild with `make pretrained`")
    return str(path)

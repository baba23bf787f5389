"""``handkit-capture``: images, a video, a webcam, a dataset or a RealSense bag -> tracked, filtered
per-hand records (JSON Lines) + an annotated video, with the MediaPipe or the handkit backend.

    handkit-capture source=clip.mp4                                   # MediaPipe Hands (pretrained)
    handkit-capture source=0 max_frames=300                           # webcam 0
    handkit-capture source=photo.jpg backend=handkit                  # the shipped handkit models
    handkit-capture source=clip.mp4 backend=handkit \\
        backends.handkit.detector=runs/.../det/last.ckpt backends.handkit.pose=runs/.../pose/last.ckpt

Per run it writes into ``paths.output_dir``: ``config.yaml``, ``records.jsonl`` (the stream
``handkit-teleop pilot=recorded`` plays; each record names its source file), the annotated output
(``annotated.mp4`` for a sequence, ``annotated/`` with one PNG per image for stills) and
``summary.json`` (frames, records per side, misses, per-stage ms per frame).
"""

from __future__ import annotations

import json
import logging
from typing import Any

from omegaconf import DictConfig, OmegaConf

from handkit.cli.app import hydra_app
from handkit.config import register_resolvers
from handkit.outputs import claim_run_dir, exit_cleanly_on_sigterm

log = logging.getLogger(__name__)
register_resolvers()


def capture(cfg: DictConfig) -> dict[str, Any]:
    """One capture run: source -> chain -> records + annotated output + summary in the run folder."""
    from handkit.capture import pipeline as chain  # numpy, OpenCV, the backends: once a run starts

    out_dir = claim_run_dir(cfg.paths.output_dir, "handkit-capture")
    (out_dir / "config.yaml").write_text(OmegaConf.to_yaml(cfg, resolve=True))
    settings = OmegaConf.to_container(cfg, resolve=True)
    source, frames, count = chain.open_capture_source(settings["source"], float(cfg.fps), cfg.max_frames)
    described = source.describe()
    still = chain.stills_settings(settings, source)
    if still is not None:
        log.info("%s: still images, each detected afresh (tracker.min_hits 1, no filter, MediaPipe static "
                 "mode); stills=false treats them as a video", described.get("path"))
        settings = still
    else:
        log.info("%s: a sequence (hands tracked and filtered from frame to frame); stills=true treats its frames "
                 "as unrelated photos", described.get("path"))
    pipeline = chain.pipeline_from_settings(settings, float(source.fps))
    name = cfg.annotated
    if name == "auto":
        name = "annotated" if still is not None else "annotated.mp4"
    path = described.get("path")
    header = {"source": described, "mode": "stills" if still is not None else "sequence"}
    summary = chain.run_capture(pipeline, frames, out_dir / cfg.records, None if name is None else out_dir / name,
                                header=header, inputs=[path] if path and not str(path).startswith("camera") else [],
                                frame_count=count, stills=still is not None)
    summary = {"source": described, "mode": header["mode"], "records_file": cfg.records, "annotated": name,
               **summary}
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2, default=str) + "\n")
    log.info("%d frames, records left %d / right %d, %.1f frames/s -> %s", summary["frames"],
             summary["records"]["left"], summary["records"]["right"], summary["fps"], out_dir)
    why = no_records_cause(summary, settings)
    if why:
        log.warning("%d hands detected but no record written: %s", summary["detections"], why)
    return summary


def no_records_cause(summary: dict[str, Any], settings: dict[str, Any]) -> str | None:
    """Why a run whose backend detected hands wrote no record (None when it wrote some, or saw none)."""
    if summary["detections"] == 0 or sum(summary["records"].values()) > 0:
        return None
    causes = []
    if summary["unconfirmed"]:
        causes.append(f"{summary['unconfirmed']} detections were not confirmed by the tracker (tracker.min_hits="
                      f"{settings['tracker']['min_hits']}: a hand must be seen in that many frames in a row; "
                      "stills=true for unrelated photos)")
    if summary["no_wrist"]:
        causes.append(f"{summary['no_wrist']} hands had no absolute wrist or 3D joints (no usable depth and no "
                      "intrinsics K for the size prior, or a pose network that gave none)")
    return "; ".join(causes) or "every detection was dropped (see summary.json)"


@hydra_app("capture")
def main(cfg: DictConfig) -> None:
    exit_cleanly_on_sigterm()
    capture(cfg)


if __name__ == "__main__":
    main()

"""Start-up of the command-line tools, as a user meets it: ``--help`` of each console script, and a
whole ``handkit-capture`` of one photo (process start to exit), wall-clock seconds.

Run: ``python benchmarks/bench_startup.py [--repeats 5] [--out reports/startup.md]``. Each command
runs as its own process (the installed console scripts beside this Python), one after another,
``--repeats`` times after one untimed warm-up run (a warm disk cache, as for a user's second
command). The photo is frame 0 of :func:`data_tools.synth_video.write_synth_video`'s two-hand clip
(256² px), captured with the default MediaPipe backend and with ``backend=handkit`` (the shipped
models). The goals (issue 27): ``--help`` under 2 s, one MediaPipe photo under 4 s on 2 cores.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repo root, for benchmarks.*

from benchmarks.machine import machine_line
from data_tools.synth_video import write_synth_video
from handkit.outputs import atomic_output_file
from handkit.reports.stamp import stamp_line

BIN = Path(sys.executable).parent
TOOLS = ("handkit-train", "handkit-eval", "handkit-capture", "handkit-teleop", "handkit-export", "handkit-report",
         "handkit-data")


def wall_seconds(cmd: list[str], repeats: int, cwd: Path) -> list[float]:
    """Wall time of ``cmd`` run ``repeats`` times after one untimed run; CalledProcessError if it fails."""
    times = []
    for k in range(repeats + 1):
        start = time.perf_counter()
        subprocess.run(cmd, cwd=cwd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        if k:
            times.append(time.perf_counter() - start)
    return times


def row(what: str, times: list[float], goal: float) -> str:
    med = statistics.median(times)
    return (f"| {what} | {med:.2f} | {min(times):.2f} | {max(times):.2f} | {goal:g} | "
            f"{'yes' if med < goal else 'no'} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1] / "reports" / "startup.md")
    args = ap.parse_args()
    lines = ["# Start-up of the command-line tools", "",
             ("Wall-clock seconds from process start to exit, median / min / max of "
              f"{args.repeats} runs after one untimed run (`benchmarks/bench_startup.py`)."), "",
             "| command | median s | min s | max s | goal s | met |", "| --- | ---: | ---: | ---: | ---: | --- |"]
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        for tool in TOOLS:
            lines.append(row(f"`{tool} --help`", wall_seconds([str(BIN / tool), "--help"], args.repeats, work), 2.0))
            print(lines[-1], flush=True)
        write_synth_video(work / "clip.mp4", seconds=0.2, size=256)
        cap = cv2.VideoCapture(str(work / "clip.mp4"))
        cv2.imwrite(str(work / "photo.png"), cap.read()[1])
        cap.release()
        for backend, goal in (("mediapipe", 4.0), ("handkit", 4.0)):
            cmd = [str(BIN / "handkit-capture"), f"source={work / 'photo.png'}", f"backend={backend}",
                   f"hydra.run.dir={work / 'run'}"]
            times = wall_seconds(cmd, args.repeats, work)
            found = sum(json.loads((work / "run" / "summary.json").read_text())["records"].values())
            if found < 1:
                raise SystemExit(f"backend={backend}: no hand record from the photo; the timing would not be a capture")
            lines.append(row(f"`handkit-capture source=photo.png backend={backend}` (256² px, one hand record or more)",
                             times, goal))
            print(lines[-1], flush=True)
    lines += ["", ("The capture runs write their run folder (records, annotated PNG, summary) each time and must "
                   "record at least one hand. The handkit backend runs the shipped ONNX models through ONNX Runtime "
                   "without importing torch (tests/capture/test_startup.py keeps it so)."), "",
              machine_line(), ""]
    with atomic_output_file(args.out, "bench_startup", force=False) as tmp_out:
        tmp_out.write_text("\n".join([*lines, "", stamp_line(), ""]))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()

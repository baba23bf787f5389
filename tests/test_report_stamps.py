"""Committed reports are artefacts of the code: each Markdown report under ``reports/`` ends with the
stamp of :mod:`handkit.reports.stamp` (command, handkit version, commit, report format), and none is
stamped with an older report format than the code writes. The reports written before stamps existed
are listed in :data:`UNSTAMPED`, a list that may only shrink: regenerating one stamps it, and then it
must leave the list."""

from __future__ import annotations

import sys
from pathlib import Path

from handkit.reports.stamp import REPORT_FORMAT, read_stamp, stamp_line

REPORTS = Path(__file__).resolve().parents[1] / "reports"

#: Reports produced before the stamp (and by code older than the current report format): to be
#: regenerated with the current code (issue 28). Nothing may be added here.
UNSTAMPED = {
    "capture_latency.md", "detection.md", "detection_sides.md", "detection_speed.md",
    "fusion.md", "gesture_speed.md", "gestures.md", "gestures_per_class.md", "gestures_sota.md",
    "gestures_teleop.md", "perf.md", "pose3d_ablation.md",
    "teleop_closed_loop/teleop_b8.md", "teleop_closed_loop/teleop_closed_loop.md",
    "teleop_gain_sweep/teleop_b8.md", "teleop_noise_sweep/teleop_b8.md",
}


def committed_reports() -> dict[str, str]:
    return {p.relative_to(REPORTS).as_posix(): p.read_text(encoding="utf-8") for p in sorted(REPORTS.rglob("*.md"))}


def test_every_committed_report_is_stamped_with_the_current_format():
    reports = committed_reports()
    unstamped = sorted(name for name, text in reports.items() if read_stamp(text) is None)
    assert set(unstamped) <= UNSTAMPED, f"reports without a provenance stamp: {sorted(set(unstamped) - UNSTAMPED)}"
    regenerated = sorted(UNSTAMPED - set(unstamped))
    assert not regenerated, f"stamped now, so take them off UNSTAMPED: {regenerated}"
    old = {name: read_stamp(text)["format"] for name, text in reports.items()
           if read_stamp(text) is not None and read_stamp(text)["format"] < REPORT_FORMAT}
    assert not old, f"reports of an older report format than the code's ({REPORT_FORMAT}); regenerate them: {old}"


def test_a_stamp_names_the_command_version_commit_and_format(monkeypatch):
    monkeypatch.setattr(sys, "argv", ["/venv/bin/handkit-report", "ablation", "runs/x y", "--out", "reports/"])
    line = stamp_line()
    stamp = read_stamp(f"# A table\n\n| a |\n\n{line}\n")
    assert stamp["command"] == "handkit-report ablation 'runs/x y' --out reports/"
    assert stamp["format"] == REPORT_FORMAT and stamp["version"] and stamp["commit"]
    assert read_stamp("# no stamp here\n") is None

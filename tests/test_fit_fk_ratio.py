"""handkit-data fit-fk-ratio: the closed-form FK ratio on a tiny dataset whose true r is known, the
skip reasons, the no-qualifying-hand error, the --out guard, and a run on synthetic scenes."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from data_tools.cli import main
from data_tools.fit_fk_ratio import SKIP_REASONS, fit_fk_ratio, write_fit
from handkit.data import schema
from handkit.outputs import OutputError
from handkit.skeleton import BODY_ARM_CHAINS, BODY_FORMAT, NUM_BODY_KEYPOINTS, NUM_HAND_JOINTS

R_TRUE = {"left": 0.25, "right": 0.45}
N_SAMPLES = 10
SPLITS = ("train",) * 7 + ("val",) * 3


def make_fk_dataset(root: Path, seed: int = 0, extra_instances=(), with_bodies: bool = True,
                    r_true: dict = R_TRUE, offset_px: float = 8.0) -> tuple[Path, dict]:
    """N_SAMPLES images, one body and two hands each. Hand centres (box centre and mean of the
    annotated joints alike) sit at w + r_true[side] (w - e) plus a random offset of up to
    ``offset_px`` at right angles to the forearm, which leaves the least-squares r of each side
    exactly r_true[side]. Returns the folder and the per-side sums of squared forearm lengths
    (px^2), the weights of the pooled r."""
    rng = np.random.default_rng(seed)
    samples, instances, bodies = [], [], []
    weights = {"left": 0.0, "right": 0.0}
    for i, split in enumerate(SPLITS):
        sid = f"fk/{i:06d}"
        samples.append({"sample_id": sid, "dataset": "fk", "split": split, "image_path": f"rgb/{i:06d}.png",
                            "image_width": 640, "image_height": 480})
        body = rng.uniform([100, 100], [540, 380], (NUM_BODY_KEYPOINTS, 2))
        for j, side in enumerate(("left", "right")):
            w_i, e_i = BODY_ARM_CHAINS[side]
            w, e = body[w_i], body[e_i]
            f = w - e
            weights[side] += float(f @ f)
            normal = np.array([-f[1], f[0]]) / np.linalg.norm(f)
            c = w + r_true[side] * f + normal * rng.uniform(-offset_px, offset_px)
            half = rng.uniform(10, 40, 2)
            kp = c + rng.uniform(-30, 30, (NUM_HAND_JOINTS, 2))
            state = np.full(NUM_HAND_JOINTS, 2, np.uint8)
            state[15:] = 0  # ring / little not annotated: their (far away) coordinates must not count
            kp[15:] = c + 500.0
            kp[:15] += c - kp[:15].mean(axis=0)  # the annotated joints average to c exactly
            instances.append({"sample_id": sid, "instance_id": j, "hand_side": side, "side_source": "annotation",
                                  "bbox_xyxy": [*(c - half), *(c + half)], "bbox_source": "annotation",
                                  "kp2d": kp, "kp2d_state": state, "body_id": 100 + i})
        state = np.full(NUM_BODY_KEYPOINTS, 2, np.uint8)
        bodies.append({"body_id": 100 + i, "sample_id": sid, "format": BODY_FORMAT, "kp2d": body, "kp2d_state": state})
    instances.extend(extra_instances)
    sample_tab = schema.table_from_records("samples", samples)
    with schema.atomic_dataset_dir(root) as tmp:
        schema.write_tables(tmp, schema.make_manifest("fk", sample_tab), sample_tab,
                            schema.table_from_records("instances", instances),
                            schema.table_from_records("bodies", bodies) if with_bodies else None)
    return root, weights


def _hand(sample: int, k: int, side: str = "left", body_id: int | None | str = "own") -> dict:
    """An extra hand of sample ``sample`` (a box, no joints) linked to its own body by default."""
    c = np.array([320.0, 240.0])
    return {"sample_id": f"fk/{sample:06d}", "instance_id": k, "hand_side": side, "side_source": "annotation",
                "bbox_xyxy": [*(c - 10), *(c + 10)], "bbox_source": "annotation",
                "body_id": 100 + sample if body_id == "own" else body_id}


def _pooled(weights: dict) -> float:
    return sum(R_TRUE[s] * weights[s] for s in weights) / sum(weights.values())


@pytest.mark.parametrize("hand_center", ["bbox", "kp2d"])
def test_recovers_the_true_ratio(tmp_path, hand_center):
    root, weights = make_fk_dataset(tmp_path / "fk")
    fit = fit_fk_ratio(root, hand_center=hand_center)
    assert fit["hands_used"] == fit["hands_total"] == 2 * N_SAMPLES
    assert set(fit["skipped"].values()) == {0}
    for side in ("left", "right"):
        assert fit["groups"][side]["hands"] == N_SAMPLES
        assert fit["groups"][side]["fk_ratio"] == pytest.approx(R_TRUE[side], abs=1e-5)
    assert fit["fk_ratio"] == pytest.approx(_pooled(weights), abs=1e-5)
    assert fit["groups"]["all"]["fk_ratio"] == pytest.approx(fit["fk_ratio"])
    assert fit["config"] == f"model.fk_ratio={fit['fk_ratio']:.4f}"


def test_single_ratio_gives_zero_residual(tmp_path):
    """Same r on both sides and no perpendicular offset: r exact, residuals ~0."""
    root, _ = make_fk_dataset(tmp_path / "fk", r_true={"left": 0.3, "right": 0.3}, offset_px=0.0)
    fit = fit_fk_ratio(root)
    assert fit["fk_ratio"] == pytest.approx(0.3, abs=1e-5)
    for g in ("left", "right", "all"):
        assert fit["groups"][g]["residual_px"]["p90"] < 1e-3
        assert fit["groups"][g]["residual_rel_forearm"]["p90"] < 1e-5


def test_residuals_are_the_perpendicular_offsets(tmp_path):
    """One r on both sides: the pooled fit is exact and each residual is the hand's perpendicular
    offset (at most 8 px); with two sides' r the residuals of the pooled r also hold the along-arm miss."""
    root, _ = make_fk_dataset(tmp_path / "fk", r_true={"left": 0.35, "right": 0.35})
    fit = fit_fk_ratio(root, splits=["train"])
    assert fit["splits"] == ["train"] and fit["hands_used"] == 14
    assert fit["fk_ratio"] == pytest.approx(0.35, abs=1e-5)
    for g in ("left", "right", "all"):
        res = fit["groups"][g]["residual_px"]
        assert 0 < res["median"] <= res["p90"] <= 8.0 + 1e-3
    split_sides = fit_fk_ratio(make_fk_dataset(tmp_path / "two")[0])
    assert split_sides["groups"]["left"]["residual_px"]["median"] > 8.0


def test_skip_reasons_are_counted(tmp_path):
    extra = [
        _hand(0, 2, body_id=None),                       # no body
        _hand(0, 3, body_id=999),                        # body_id not found
        _hand(1, 2, body_id=102),                        # the body of another image: not found either
        _hand(1, 3, side="unknown"),                     # side unknown
        _hand(2, 2, side="right"),                       # fine (the ordinary body of sample 2)
    ]
    root, _ = make_fk_dataset(tmp_path / "fk", extra_instances=extra)
    # wrist/elbow missing, zero forearm and another format: edit bodies in place
    bodies = pq.read_table(root / "bodies.parquet").to_pylist()
    bodies[3]["kp2d_state"][BODY_ARM_CHAINS["left"][1]] = 0          # sample 3: left elbow not annotated
    rw, re = BODY_ARM_CHAINS["right"]
    bodies[4]["kp2d"][2 * re:2 * re + 2] = bodies[4]["kp2d"][2 * rw:2 * rw + 2]  # sample 4: right forearm 0
    bodies[5]["kp2d"][2 * BODY_ARM_CHAINS["right"][0]] = float("nan")  # sample 5: right wrist not finite
    bodies[6]["format"] = "coco17"                                     # sample 6: another keypoint set
    pq.write_table(schema.table_from_records("bodies", bodies), root / "bodies.parquet")

    fit = fit_fk_ratio(root)
    assert list(fit["skipped"]) == list(SKIP_REASONS)
    assert fit["skipped"] == {
        "no body": 1, "body_id not found": 2, "side unknown": 1, f"body not {BODY_FORMAT}": 2,
        "wrist/elbow missing": 2, "hand centre missing": 0, "zero forearm": 1,
    }
    assert fit["hands_total"] == 2 * N_SAMPLES + len(extra)
    assert fit["hands_used"] == fit["hands_total"] - sum(fit["skipped"].values())
    # kp2d centres: the extra hands have no annotated joints
    fit2 = fit_fk_ratio(root, hand_center="kp2d")
    assert fit2["skipped"]["hand centre missing"] == 1 and fit2["hands_used"] == fit["hands_used"] - 1


def test_no_qualifying_hand_is_a_named_error(tmp_path, capsys):
    root, _ = make_fk_dataset(tmp_path / "nobodies", with_bodies=False)
    with pytest.raises(ValueError, match=r"nobodies/bodies.parquet: no hand qualifies .*no bodies table"):
        fit_fk_ratio(root)
    assert main(["fit-fk-ratio", str(root)]) == 2
    assert "bodies.parquet: no hand qualifies" in capsys.readouterr().out

    extra = [_hand(0, 2, side="unknown")]
    root, _ = make_fk_dataset(tmp_path / "fk", extra_instances=extra)
    _retag_split(root, 0, "test")
    with pytest.raises(ValueError, match=r"fk/instances.parquet: no hand qualifies .*1 hands in split test; "
                                         r"side unknown: 1"):
        fit_fk_ratio(root, splits=["test"])
    with pytest.raises(ValueError, match=r"samples.parquet: no split 'nope'; the dataset has 'test', 'tr"):
        fit_fk_ratio(root, splits=["nope"])
    with pytest.raises(ValueError, match="hand_center"):
        fit_fk_ratio(root, hand_center="mask")


def _retag_split(root: Path, index: int, split: str) -> None:
    """Move sample ``index`` into ``split`` and drop its two ordinary hands (only the extras stay)."""
    samples = pq.read_table(root / "samples.parquet").to_pylist()
    samples[index]["split"] = split
    pq.write_table(schema.table_from_records("samples", samples), root / "samples.parquet")
    sid = samples[index]["sample_id"]
    inst = [r for r in pq.read_table(root / "instances.parquet").to_pylist()
            if r["sample_id"] != sid or r["hand_side"] == "unknown"]
    pq.write_table(schema.table_from_records("instances", inst), root / "instances.parquet")


def test_cli_prints_and_writes_json(tmp_path, capsys):
    root, weights = make_fk_dataset(tmp_path / "fk")
    out = tmp_path / "fits" / "fk_ratio.json"
    assert main(["fit-fk-ratio", str(root), "--split", "train", "--split", "val", "--hand-center", "kp2d",
                 "--out", str(out)]) == 0
    text = capsys.readouterr().out
    r = _pooled(weights)
    assert f"r = {r:.4f} from 20 of 20 hands" in text
    assert f"model.fk_ratio={r:.4f}" in text and "skipped: none" in text
    fit = json.loads(out.read_text())
    assert fit["dataset"] == str(root.resolve()) and fit["splits"] == ["train", "val"]
    assert fit["hand_center"] == "kp2d" and fit["fk_ratio"] == pytest.approx(r, abs=1e-5)
    assert fit["groups"]["right"]["fk_ratio"] == pytest.approx(R_TRUE["right"], abs=1e-5)
    assert main(["fit-fk-ratio", str(root), "--out", str(out)]) == 0  # its own earlier output: replaced
    assert json.loads(out.read_text())["hand_center"] == "bbox"


def test_out_is_guarded(tmp_path, capsys):
    root, _ = make_fk_dataset(tmp_path / "fk")
    before = sorted(p.name for p in root.iterdir())
    inside = root / "fit.json"
    with pytest.raises(OutputError, match="inside the input"):
        write_fit({"fk_ratio": 0.3}, inside, root, force=True)
    assert main(["fit-fk-ratio", str(root), "--out", str(inside), "--force"]) == 2
    assert "inside the input" in capsys.readouterr().out and not inside.exists()
    foreign = tmp_path / "notes.json"
    foreign.write_text("mine")
    assert main(["fit-fk-ratio", str(root), "--out", str(foreign)]) == 2
    assert foreign.read_text() == "mine"
    assert main(["fit-fk-ratio", str(root), "--out", str(foreign), "--force"]) == 0
    assert json.loads(foreign.read_text())["hands_used"] == 2 * N_SAMPLES
    assert sorted(p.name for p in root.iterdir()) == before  # nothing written into the dataset


def test_synthetic_scenes_put_the_hand_beyond_the_wrist(tmp_path):
    """Synthetic scenes root each hand at its wrist with the fingers continuing the forearm
    (handkit/data/synth/body.py), so every hand qualifies and r lies beyond the wrist, near the
    0.3 default (about 0.28 on 300 scenes at 256 px)."""
    from handkit.data.synth import generate_dataset

    root = generate_dataset(tmp_path / "scenes", n=8, seed=5, kind="scenes", image_size=96, progress=False)
    fit = fit_fk_ratio(root)
    assert fit["hands_used"] == fit["hands_total"] == 16 and set(fit["skipped"].values()) == {0}
    assert 0.1 < fit["fk_ratio"] < 0.5
    assert fit["groups"]["left"]["hands"] == fit["groups"]["right"]["hands"] == 8

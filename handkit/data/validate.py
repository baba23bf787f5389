"""Check a dataset folder against the unified format (:mod:`handkit.data.schema`).

:func:`validate_dataset` returns every problem it finds as a :class:`Violation` naming the table,
row (sample / instance / body) and column. All row checks are vectorised over whole columns, so a
dataset of 100k hands validates in seconds; only the violations themselves are built per row.
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from handkit.data import schema
from handkit.skeleton import HAND_JOINT_NAMES, SIDES

#: Boxes may reach this far outside [0, W] x [0, H] (pixel centres sit at integer coordinates).
BOX_TOL_PX = 1.0
VALID_STATES = (0, 1, 2, 3)
MANIFEST_KEYS = {"format_version": str, "dataset": str, "image_root": str, "splits": dict}
#: ``kp3d_frame`` values for which kp2d must equal the projection of kp3d (null counts as metric).
METRIC_KP3D_FRAMES = ("color_camera",)


@dataclasses.dataclass(frozen=True)
class Violation:
    """One problem: where it is (table, row, column) and what is wrong."""

    table: str
    sample_id: str | None
    instance_id: int | None
    column: str | None
    message: str

    def __str__(self) -> str:
        where = []
        if self.sample_id is not None:
            where.append(f"sample={self.sample_id}")
        if self.instance_id is not None:
            where.append(f"{'body' if self.table == 'bodies' else 'instance'}={self.instance_id}")
        text = self.table + (f"[{', '.join(where)}]" if where else "")
        if self.column:
            text += f".{self.column}"
        return f"{text}: {self.message}"


class _Checker:
    """Tables of one dataset, the columns fit for checking, and the violations found so far."""

    def __init__(self, root: Path, reproj_tol_px: float, check_files: bool):
        self.root = root
        self.reproj_tol_px = reproj_tol_px
        self.check_files = check_files
        self.violations: list[Violation] = []
        self.manifest: dict | None = None
        self.tables: dict[str, pa.Table] = {}
        self.usable: dict[str, set[str]] = {}
        self.sample_index: pd.Index | None = None
        self._ids: dict[str, tuple[list | None, list | None]] = {}

    # ------------------------------------------------------------------ helpers
    def add(self, table: str, column: str | None, message: str, sample_id=None, instance_id=None) -> None:
        self.violations.append(Violation(table, sample_id, instance_id, column, message))

    def has(self, table: str, *columns: str) -> bool:
        return table in self.tables and all(c in self.usable[table] for c in columns)

    def ids(self, table: str) -> tuple[list | None, list | None]:
        """Per-row (sample_id, instance_id / body_id) lists used to name rows; None where unusable."""
        if table in self._ids:
            return self._ids[table]
        second = {"instances": "instance_id", "bodies": "body_id"}.get(table)
        sample_ids = self.tables[table].column("sample_id").to_pylist() if self.has(table, "sample_id") else None
        row_ids = self.tables[table].column(second).to_pylist() if second and self.has(table, second) else None
        self._ids[table] = sample_ids, row_ids
        return self._ids[table]

    def values(self, table: str, name: str) -> np.ndarray:
        return self.tables[table].column(name).to_numpy(zero_copy_only=False)

    def rows(self, table: str, mask: np.ndarray, column: str, message: str | Callable[[int], str]) -> None:
        """Add one violation per True row of ``mask``; ``message`` may be a function of the row index."""
        rows = np.flatnonzero(mask)
        if len(rows) == 0:
            return
        sample_ids, row_ids = self.ids(table)
        for i in rows.tolist():
            self.add(
                table,
                column,
                message(i) if callable(message) else message,
                None if sample_ids is None else sample_ids[i],
                None if row_ids is None else row_ids[i],
            )

    def array(self, table: str, name: str) -> np.ndarray:
        return schema.column_array(self.tables[table], table, name)

    def nulls(self, table: str, name: str) -> np.ndarray:
        return np.asarray(self.tables[table].column(name).is_null().to_numpy(zero_copy_only=False), bool)

    # ------------------------------------------------------------------ reading
    def read_manifest(self) -> None:
        path = self.root / "manifest.json"
        if not path.is_file():
            self.add("manifest", None, f"{path} does not exist")
            return
        try:
            manifest = json.loads(path.read_text())
        except json.JSONDecodeError as e:
            self.add("manifest", None, f"invalid JSON ({e})")
            return
        if not isinstance(manifest, dict):
            self.add("manifest", None, "top level is not a JSON object")
            return
        for key, kind in MANIFEST_KEYS.items():
            if key not in manifest:
                self.add("manifest", key, "required key missing")
            elif not isinstance(manifest[key], kind):
                self.add("manifest", key, f"{manifest[key]!r} is not a {kind.__name__}")
                del manifest[key]
        self.manifest = manifest
        if "format_version" in manifest and manifest["format_version"] != schema.FORMAT_VERSION:
            self.add(
                "manifest", "format_version",
                f"{manifest['format_version']!r} != supported {schema.FORMAT_VERSION!r}",
            )
        convention = manifest.get("keypoint_convention", schema.KEYPOINT_CONVENTION)
        if convention != schema.KEYPOINT_CONVENTION:
            self.add("manifest", "keypoint_convention", f"{convention!r} != {schema.KEYPOINT_CONVENTION!r}")

    def read_tables(self) -> None:
        for name in schema.TABLES:
            path = self.root / f"{name}.parquet"
            if not path.is_file():
                if name != "bodies":
                    self.add(name, None, f"{path} does not exist")
                continue
            try:
                self.tables[name] = pq.read_table(path)
            except (OSError, pa.ArrowException) as e:
                self.add(name, None, f"{path} is not a readable Parquet file ({e})")

    # ------------------------------------------------------------------ checks
    def check_columns(self, table: str) -> None:
        """Names and arrow types exactly as in the schema; a column passing both is 'usable'."""
        tab = self.tables[table]
        expected = {c.name: c for c in schema.COLUMNS[table]}
        usable = set()
        for name in tab.column_names:
            if name not in expected:
                self.add(table, name, "column not in the schema")
        for name, col in expected.items():
            if name not in tab.column_names:
                self.add(table, name, "column missing")
            elif tab.schema.field(name).type != col.arrow_type:
                self.add(table, name, f"dtype {tab.schema.field(name).type} != schema {col.arrow_type}")
            else:
                usable.add(name)
        if set(tab.column_names) == set(expected) and tab.column_names != list(expected):
            self.add(table, None, f"column order {tab.column_names} differs from the schema {list(expected)}")
        self.usable[table] = usable
        for col in schema.COLUMNS[table]:
            if not col.nullable and col.name in usable:
                self.rows(table, self.nulls(table, col.name), col.name, "null in a non-nullable column")

    def check_splits(self) -> None:
        if self.manifest is None or "splits" not in self.manifest or not self.has("samples", "split"):
            return
        counts = pd.Series(self.values("samples", "split")).value_counts()
        actual = {str(k): int(v) for k, v in counts.items()}
        declared = self.manifest["splits"]
        if declared != actual:
            self.add("manifest", "splits", f"declared {declared} but samples table has {actual}")

    def check_samples(self) -> None:
        t = "samples"
        if t not in self.tables:
            return
        if self.has(t, "sample_id"):
            sample_ids = pd.Series(self.values(t, "sample_id"))
            counts = sample_ids.value_counts()
            for sid, n in counts[counts > 1].items():
                self.add(t, "sample_id", f"duplicate sample_id ({n} rows)", sample_id=sid)
            self.sample_index = pd.Index(sample_ids.drop_duplicates())
        for name in ("image_width", "image_height", "depth_width", "depth_height"):
            if self.has(t, name):
                size = self.tables[t].column(name).fill_null(1).to_numpy()
                self.rows(t, size <= 0, name, lambda i, s=size: f"size {s[i]} <= 0")
        if self.has(t, "depth_encoding"):
            self.check_enum(t, "depth_encoding", schema.DEPTH_ENCODINGS)
        if self.has(t, "depth_path", "depth_encoding"):
            missing = ~self.nulls(t, "depth_path") & self.nulls(t, "depth_encoding")
            self.rows(t, missing, "depth_encoding", "depth_path set but depth_encoding null")
        for name in ("K", "K_depth", "T_depth_to_color"):
            if self.has(t, name):
                finite = np.isfinite(self.array(t, name)).all(axis=(1, 2))
                bad = ~self.nulls(t, name) & ~finite
                self.rows(t, bad, name, "non-finite values")
        if self.check_files:
            for name in ("image_path", "depth_path", "mask_path"):
                if self.has(t, name):
                    self.check_files_exist(name)

    def check_files_exist(self, name: str) -> None:
        image_root = schema.HandDataset(self.root, self.manifest or {}, None, None, None).image_root
        paths = pd.Series(self.values("samples", name))
        present = paths.notna()
        exists = {p: os.path.isfile(image_root / p) for p in paths[present].unique()}
        missing = present & ~paths.map(exists).fillna(False).astype(bool)
        self.rows("samples", missing.to_numpy(), name, lambda i: f"file not found: {image_root / paths[i]}")

    def check_enum(self, table: str, name: str, allowed: tuple[str, ...]) -> None:
        values = self.tables[table].column(name)
        bad = pc.and_(pc.is_valid(values), pc.invert(pc.is_in(values, pa.array(allowed)))).to_numpy(
            zero_copy_only=False
        )
        raw = self.values(table, name)
        self.rows(table, bad, name, lambda i: f"{raw[i]!r} not in {allowed}")

    def sample_rows(self, table: str) -> np.ndarray | None:
        """Row of samples for each row of ``table`` (-1 where the sample_id is unknown)."""
        if self.sample_index is None or not self.has(table, "sample_id"):
            return None
        return self.sample_index.get_indexer(self.values(table, "sample_id"))

    def check_instances(self) -> None:
        t = "instances"
        if t not in self.tables:
            return
        srow = self.sample_rows(t)
        if srow is not None:
            self.rows(t, srow < 0, "sample_id", "sample_id not in the samples table")
        if self.has(t, "sample_id", "instance_id"):
            keys = pd.DataFrame({"s": self.values(t, "sample_id"), "i": self.values(t, "instance_id")})
            self.rows(t, keys.duplicated(keep="first").to_numpy(), "instance_id", "duplicate instance_id")
        for name, allowed in (
            ("hand_side", SIDES),
            ("side_source", schema.SIDE_SOURCES),
            ("bbox_source", schema.BBOX_SOURCES),
            ("kp3d_frame", schema.KP3D_FRAMES),
        ):
            if self.has(t, name):
                self.check_enum(t, name, allowed)
        if self.has(t, "bbox_xyxy"):
            self.check_boxes(srow)
        for kp in ("kp2d", "kp3d"):
            if self.has(t, kp, f"{kp}_state"):
                self.check_keypoint_states(t, kp, self.array(t, kp), self.array(t, f"{kp}_state"))
        if self.has(t, "kp2d", "kp2d_state", "kp3d", "kp3d_state", "kp3d_frame") and srow is not None:
            self.check_reprojection(srow)
        if self.has(t, "body_id"):
            body_ids = self.tables[t].column("body_id")
            known = self.values("bodies", "body_id") if self.has("bodies", "body_id") else np.array([], np.int32)
            bad = pc.and_(pc.is_valid(body_ids), pc.invert(pc.is_in(body_ids, pa.array(known, pa.int32()))))
            self.rows(t, bad.to_numpy(zero_copy_only=False), "body_id", "body_id not in the bodies table")

    def check_boxes(self, srow: np.ndarray | None) -> None:
        t = "instances"
        box = self.array(t, "bbox_xyxy").astype(np.float64)
        finite = np.isfinite(box).all(axis=1) & ~self.nulls(t, "bbox_xyxy")
        self.rows(t, ~finite, "bbox_xyxy", "non-finite box")
        inverted = finite & ((box[:, 0] > box[:, 2]) | (box[:, 1] > box[:, 3]))
        self.rows(t, inverted, "bbox_xyxy", lambda i: f"box {_fmt(box[i])} has x0 > x1 or y0 > y1")
        if srow is None or not self.has("samples", "image_width", "image_height"):
            return
        known = srow >= 0
        w = np.full(len(box), np.inf)
        h = np.full(len(box), np.inf)
        w[known] = self.values("samples", "image_width")[srow[known]]
        h[known] = self.values("samples", "image_height")[srow[known]]
        tol = BOX_TOL_PX
        outside = finite & known & (
            (box[:, 0] < -tol) | (box[:, 1] < -tol) | (box[:, 2] > w + tol) | (box[:, 3] > h + tol)
        )
        self.rows(
            t, outside, "bbox_xyxy",
            lambda i: f"box {_fmt(box[i])} outside the {w[i]:.0f}x{h[i]:.0f} image",
        )

    def check_keypoint_states(self, table: str, kp: str, values: np.ndarray, state: np.ndarray) -> None:
        """States in VALID_STATES; null keypoints have all states 0; annotated joints are finite."""
        col = f"{kp}_state"
        bad_code = ~np.isin(state, VALID_STATES)
        self.rows(
            table, bad_code.any(axis=1), col,
            lambda i: f"state codes {sorted(set(state[i][bad_code[i]].tolist()))} not in {VALID_STATES}",
        )
        null = self.nulls(table, kp)
        annotated = state > 0
        self.rows(
            table, null & annotated.any(axis=1), col,
            lambda i: f"{kp} is null but {int(annotated[i].sum())} joints have state > 0",
        )
        nonfinite = ~null[:, None] & annotated & ~np.isfinite(values).all(axis=-1)
        self.rows(
            table, nonfinite.any(axis=1), kp,
            lambda i: f"non-finite values on annotated joints {np.flatnonzero(nonfinite[i]).tolist()}",
        )

    def check_reprojection(self, srow: np.ndarray) -> None:
        """kp2d == K kp3d / z on joints annotated in both, for metric kp3d and samples with K."""
        t = "instances"
        if not self.has("samples", "K"):
            return
        frame = pd.Series(self.values(t, "kp3d_frame"))
        metric = (frame.isna() | frame.isin(METRIC_KP3D_FRAMES)).to_numpy()
        k_all = self.array("samples", "K")
        has_k = np.zeros(len(srow), bool)
        has_k[srow >= 0] = np.isfinite(k_all[srow[srow >= 0]]).all(axis=(1, 2))
        rows = np.flatnonzero(metric & has_k & ~self.nulls(t, "kp2d") & ~self.nulls(t, "kp3d"))
        if len(rows) == 0:
            return
        kp2d = self.array(t, "kp2d")[rows].astype(np.float64)
        kp3d = self.array(t, "kp3d")[rows].astype(np.float64)
        both = (self.array(t, "kp2d_state")[rows] > 0) & (self.array(t, "kp3d_state")[rows] > 0)
        proj = np.einsum("nij,nkj->nki", k_all[srow[rows]], kp3d)
        finite = np.isfinite(kp2d).all(axis=-1) & np.isfinite(kp3d).all(axis=-1)  # others reported above
        valid = both & finite & (kp3d[..., 2] > 0) & (proj[..., 2] > 0)
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = proj[..., :2] / proj[..., 2:3]
            err = np.where(valid, np.linalg.norm(uv - kp2d, axis=-1), 0.0)
        worst = err.max(axis=1)
        over = worst > self.reproj_tol_px
        mask = np.zeros(len(self.tables[t]), bool)
        mask[rows[over]] = True
        where = {int(r): j for j, r in enumerate(rows)}

        def message(i: int) -> str:
            j = where[i]
            joint = HAND_JOINT_NAMES[int(err[j].argmax())]
            n_over = int((err[j] > self.reproj_tol_px).sum())
            return (
                f"reprojection error {worst[j]:.1f} px > {self.reproj_tol_px:g} px "
                f"(worst joint {joint}, {n_over} joints over)"
            )

        self.rows(t, mask, "kp2d", message)

    def check_bodies(self) -> None:
        t = "bodies"
        if t not in self.tables:
            return
        srow = self.sample_rows(t)
        if srow is not None:
            self.rows(t, srow < 0, "sample_id", "sample_id not in the samples table")
        if self.has(t, "body_id"):
            dup = pd.Series(self.values(t, "body_id")).duplicated(keep="first").to_numpy()
            self.rows(t, dup, "body_id", "duplicate body_id")
        if not self.has(t, "kp2d_state"):
            return
        tab = self.tables[t]
        n_joints = pc.list_value_length(tab.column("kp2d_state")).fill_null(0).to_numpy(zero_copy_only=False)
        for name, dim in (("kp2d", 2), ("kp3d", 3)):
            if self.has(t, name):
                length = pc.list_value_length(tab.column(name)).to_numpy(zero_copy_only=False)
                bad = ~self.nulls(t, name) & (length != dim * n_joints)
                self.rows(
                    t, bad, name,
                    lambda i, ln=length, d=dim: f"{ln[i]:.0f} values, expected {d} x {n_joints[i]} joints",
                )
        states = pc.list_flatten(tab.column("kp2d_state")).to_numpy(zero_copy_only=False)
        parents = pc.list_parent_indices(tab.column("kp2d_state")).to_numpy(zero_copy_only=False)
        bad_rows = np.zeros(len(tab), bool)
        bad_rows[parents[~np.isin(states, VALID_STATES)]] = True
        self.rows(t, bad_rows, "kp2d_state", f"state codes not in {VALID_STATES}")


def _fmt(values: np.ndarray) -> str:
    return "[" + ", ".join(f"{v:.1f}" for v in values) + "]"


def validate_dataset(
    root: str | os.PathLike, *, reproj_tol_px: float = 1.0, check_files: bool = True
) -> list[Violation]:
    """Every way the dataset folder ``root`` departs from the unified format (empty list = valid)."""
    checker = _Checker(Path(root), reproj_tol_px, check_files)
    checker.read_manifest()
    checker.read_tables()
    for table in checker.tables:
        checker.check_columns(table)
    checker.check_splits()
    checker.check_samples()
    checker.check_instances()
    checker.check_bodies()
    return checker.violations

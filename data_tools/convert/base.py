"""The converter contract and the resumable, atomic conversion runner behind ``handkit-data convert``.

A converter lists its dataset's records cheaply (:meth:`Converter.items`, a deterministic order) and
converts one record at a time (:meth:`Converter.convert`) into unified-format rows. The runner
converts in shards of ``shard_size`` records into ``.<out>.partial/`` beside the output; a killed
run resumes from the shards already written (the partial folder is kept on purpose, and the
failure message says so); the finished folder is renamed onto ``out`` in one step. A bad record
raises :class:`ConversionError`; with ``on_error="skip"`` it is listed in ``errors.csv`` instead.
A conversion that writes no record is an error unless ``allow_empty``. A ``src`` without the
converter's layout is refused before anything is written, naming the first missing file or folder
(:func:`check_source`).

``out`` follows the output rules of :mod:`handkit.outputs`: absent, empty or an earlier handkit
output (``force`` replaces any other folder), and never the source, inside it, or around it.
"""

from __future__ import annotations

import abc
import csv
import dataclasses
import hashlib
import json
import os
import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from PIL import Image
from rich.progress import track

from handkit.checks import check_number
from handkit.data import schema
from handkit.outputs import check_output_dir
from handkit.pretrained import sha256_file

ERRORS_FILE = "errors.csv"
ERROR_FIELDS = ("file", "record", "field", "message")
STATE_FILE = "state.json"
#: largest accepted ``shard_size`` (records held in memory at once)
MAX_SHARD_SIZE = 1_000_000


class ConversionError(ValueError):
    """A bad source record: names the file, the record in it and the field."""

    def __init__(self, file: str | os.PathLike, record: str, field: str, message: str):
        self.file, self.record, self.field, self.message = str(file), str(record), field, message
        super().__init__(f"{self.file}: record {self.record}: field {self.field}: {message}")


@dataclasses.dataclass
class Record:
    """One converted sample: a samples row, its hands' instances rows and an optional bodies row."""

    sample: dict[str, Any]
    instances: list[dict[str, Any]]
    body: dict[str, Any] | None = None


class Converter(abc.ABC):
    """Base class of one dataset's converter (one module per dataset, see ``data_tools.convert``).

    Subclasses set ``name`` (registry key), ``dataset`` (the ``dataset`` column), ``version`` (bump
    it when the output changes) and ``splits`` (accepted ``--split`` names), describe themselves for
    ``handkit-data convert NAME --help`` (``summary``, ``source``, ``layout``, ``option_help``), and
    implement :meth:`missing_source`, :meth:`annotation_files`, :meth:`items` and :meth:`convert`.
    Images are referenced relative to the raw root ``src`` (the manifest's ``image_root``).
    """

    name: str = ""
    dataset: str = ""
    version: str = "1"
    splits: tuple[str, ...] = ()
    #: one line for ``handkit-data convert --help``
    summary: str = ""
    #: where the dataset's authors publish it: page and archive names
    source: str = ""
    #: the tree ``--src`` must hold: exactly the files the converter reads
    layout: str = ""
    #: ``--option`` name -> what it does, one per keyword of ``__init__`` (defaults are read from there)
    option_help: ClassVar[dict[str, str]] = {}

    @abc.abstractmethod
    def missing_source(self, src: Path, splits: Sequence[str] | None) -> str | None:
        """The first file or folder of :attr:`layout` (relative to the existing folder ``src``; a
        folder ends in ``/``) that converting ``splits`` (None: every split present, at least one)
        needs and ``src`` lacks; None when the layout is there. Checked before anything is written."""

    @abc.abstractmethod
    def annotation_files(self, src: Path) -> list[Path]:
        """The annotation files whose sha256 the manifest records."""

    def available_splits(self, src: Path) -> list[str]:
        """The splits present under ``src`` (converted when ``--split`` is not given)."""
        return list(self.splits)

    @abc.abstractmethod
    def items(self, src: Path, splits: Sequence[str]) -> list[Any]:
        """Cheap, deterministic list of JSON-serialisable record keys of ``splits``."""

    @abc.abstractmethod
    def convert(self, src: Path, item: Any) -> Record:
        """Convert one record; raise :class:`ConversionError` for bad input."""

    def manifest_extra(self, src: Path) -> dict[str, Any]:
        """Dataset-specific manifest entries (conventions, units, which reading of an unverified fact)."""
        return {}

    def options(self) -> dict[str, Any]:
        """The converter's settings that change its output (JSON values); part of the resume state."""
        return {}


# --------------------------------------------------------------------------- helpers for converters
def first_missing(src: Path, paths: Sequence[str]) -> str | None:
    """The first of ``paths`` (relative to ``src``; a trailing ``/`` means a folder) that ``src`` lacks."""
    for p in paths:
        if not ((src / p).is_dir() if p.endswith("/") else (src / p).is_file()):
            return p
    return None


def check_source(conv: Converter, src: Path, splits: Sequence[str] | None) -> None:
    """FileNotFoundError naming ``src`` and the first missing file or folder of the converter's
    layout (the expected tree as a note) when ``src`` is not a source folder of ``conv``."""
    if not src.is_dir():
        e = FileNotFoundError(f"{src}: source folder not found")
    else:
        missing = conv.missing_source(src, splits)
        if missing is None:
            return
        e = FileNotFoundError(f"{src}: not the {conv.name} layout: {missing} is missing")
    e.add_note(f"--src must hold (handkit-data convert {conv.name} --help):\n{conv.layout.rstrip()}")
    raise e


def image_size(path: Path, record: str) -> tuple[int, int]:
    """(width, height) from the image header; ConversionError naming the file when unreadable."""
    try:
        with Image.open(path) as im:
            return im.size
    except (OSError, ValueError) as e:
        raise ConversionError(path, record, "image", f"unreadable image ({e})") from e


def check_finite(values: Any, file: str | os.PathLike, record: str, field: str) -> np.ndarray:
    """``values`` as a float64 array; ConversionError when ragged, non-numeric, NaN or inf."""
    try:
        a = np.asarray(values, np.float64)
    except (TypeError, ValueError) as e:
        raise ConversionError(file, record, field, f"not a numeric array ({e})") from e
    if not np.isfinite(a).all():
        raise ConversionError(file, record, field, "contains NaN or inf")
    return a


def check_box_inside(box: np.ndarray, width: int, height: int, file, record: str, tol: float = 1.0) -> None:
    x0, y0, x1, y1 = (float(v) for v in box)
    if not (x0 <= x1 and y0 <= y1 and x0 >= -tol and y0 >= -tol and x1 <= width + tol and y1 <= height + tol):
        raise ConversionError(file, record, "bbox", f"box {[x0, y0, x1, y1]} outside the {width}x{height} image")


def json_kind(value: Any) -> str:
    """How a JSON value reads in an error message: ``null``, ``a boolean``, ``a list of 3``, ``a string``..."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, list):
        return f"a list of {len(value)}"
    return {dict: "an object", str: "a string", int: "a number", float: "a number"}.get(type(value), type(value).__name__)


def read_utf8_text(path: Path, what: str = "the file", error: type[ValueError] = ValueError, hint: str = "") -> str:
    """The UTF-8 text of ``path`` (a leading BOM dropped). A file that cannot be read or is not
    UTF-8 raises ``error`` (a ValueError) naming the file, ``what`` it is and, for bad bytes, the
    offset of the first (and ``hint``, e.g. what the format requires)."""
    try:
        data = path.read_bytes()
    except OSError as e:
        raise error(f"{path}: cannot read {what} ({e.strerror or e})") from e
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise error(f"{path}: not UTF-8 text (invalid byte at offset {e.start}){hint}") from e


# --------------------------------------------------------------------------- the runner
@dataclasses.dataclass
class Summary:
    written: int
    skipped: int
    reasons: dict[str, int]
    out: Path
    up_to_date: bool = False

    def __str__(self) -> str:
        if self.up_to_date:
            return f"{self.out}: up to date ({self.written} samples)"
        why = ", ".join(f"{k}: {v}" for k, v in sorted(self.reasons.items())) or "none"
        return f"wrote {self.written} samples to {self.out}; skipped {self.skipped} ({why})"


def _state(conv: Converter, src: Path, splits: Sequence[str], items: list, shard_size: int, on_error: str) -> dict[str, Any]:
    """Everything the output depends on: a partial or finished conversion is reused only if it matches."""
    return {
        "converter": conv.name,
        "converter_version": conv.version,
        "options": conv.options(),
        "on_error": on_error,
        "source_root": str(src),
        "splits": list(splits),
        "items": len(items),
        "items_sha256": hashlib.sha256(json.dumps(items).encode()).hexdigest(),
        "shard_size": shard_size,
        "source_files_sha256": {str(p.relative_to(src)): sha256_file(p) for p in conv.annotation_files(src)},
    }


def _write_shard(folder: Path, k: int, records: list[Record], errors: list[ConversionError]) -> None:
    """Write shard ``k`` (tables + errors) into a temp folder, then rename: a shard is all or nothing."""
    tmp = folder / f".{k:05d}.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    try:
        _fill_shard(tmp, records, errors)
        tmp.rename(folder / f"{k:05d}")
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _fill_shard(tmp: Path, records: list[Record], errors: list[ConversionError]) -> None:
    pq.write_table(schema.table_from_records("samples", [r.sample for r in records]), tmp / "samples.parquet")
    pq.write_table(
        schema.table_from_records("instances", [i for r in records for i in r.instances]), tmp / "instances.parquet"
    )
    pq.write_table(schema.table_from_records("bodies", [r.body for r in records if r.body]), tmp / "bodies.parquet")
    with open(tmp / ERRORS_FILE, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(ERROR_FIELDS)
        w.writerows((e.file, e.record, e.field, e.message) for e in errors)


def run_conversion(
    conv: Converter,
    src: str | os.PathLike,
    out: str | os.PathLike,
    splits: Sequence[str] | None = None,
    on_error: str = "fail",
    shard_size: int = 1000,
    progress: bool = True,
    force: bool = False,
    allow_empty: bool = False,
) -> Summary:
    """Convert ``src`` into the unified dataset folder ``out`` (see the module docstring)."""
    if on_error not in ("fail", "skip"):
        raise ValueError(f"on_error must be 'fail' or 'skip', got {on_error!r}")
    check_number("shard_size", shard_size, 1, MAX_SHARD_SIZE, integer=True)
    src = Path(src).resolve()
    unknown = set(splits or ()) - set(conv.splits)
    if unknown:
        raise ValueError(f"{conv.name}: unknown splits {sorted(unknown)}; choose from {list(conv.splits)}")
    check_source(conv, src, list(splits) if splits else None)
    out = check_output_dir(out, inputs=[src], force=force)
    splits = list(splits or conv.available_splits(src))
    items = conv.items(src, splits)
    state = _state(conv, src, splits, items, shard_size, on_error)
    if (out / "manifest.json").is_file():
        old = json.loads((out / "manifest.json").read_text())
        if old.get("conversion") == state:
            return Summary(sum(old["splits"].values()), int(old.get("skipped", 0)), {}, out, up_to_date=True)
    partial = _open_partial(out, state)
    shards = partial / "shards"
    n_shards = (len(items) + shard_size - 1) // shard_size
    todo = [k for k in range(n_shards) if not (shards / f"{k:05d}").is_dir()]
    with_bar = track(todo, description=f"{conv.name} ({len(items)} records)", disable=not progress)
    try:
        for k in with_bar:
            records, errors = [], []
            for item in items[k * shard_size : (k + 1) * shard_size]:
                try:
                    records.append(conv.convert(src, item))
                except ConversionError as e:
                    if on_error == "fail":
                        raise
                    errors.append(e)
            _write_shard(shards, k, records, errors)
    except BaseException as e:
        done = sum((shards / f"{k:05d}").is_dir() for k in range(n_shards))
        e.add_note(f"{done} of {n_shards} shards are kept in {partial}; rerun the same command to resume "
                   "(or delete that folder to start over)")
        raise
    return _finish(conv, src, out, partial, n_shards, state, force, allow_empty)


def _open_partial(out: Path, state: dict[str, Any]) -> Path:
    """The resume folder ``.<out>.partial`` for ``state``: reused when its state matches, restarted
    when it is an older conversion's, refused when it is not a conversion's at all."""
    partial = out.with_name(f".{out.name}.partial")
    if partial.exists():
        try:
            same = json.loads((partial / STATE_FILE).read_text()) == state
        except (OSError, ValueError):
            if any(partial.iterdir()) and not (partial / STATE_FILE).is_file():
                raise ValueError(f"{partial}: exists but holds no {STATE_FILE}, so it is not a handkit "
                                 "conversion's resume folder; move it away") from None
            same = False
        if not same:
            shutil.rmtree(partial)
    (partial / "shards").mkdir(parents=True, exist_ok=True)
    (partial / STATE_FILE).write_text(json.dumps(state, indent=2, sort_keys=True))
    return partial


def _read_errors(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _finish(conv: Converter, src: Path, out: Path, partial: Path, n_shards: int, state: dict, force: bool,
            allow_empty: bool) -> Summary:
    shards = partial / "shards"
    parts = [shards / f"{k:05d}" for k in range(n_shards)]
    tables = {
        t: pa.concat_tables([pq.read_table(p / f"{t}.parquet") for p in parts])
        if parts
        else schema.table_from_records(t, [])
        for t in schema.TABLES
    }
    errors = [row for p in parts for row in _read_errors(p / ERRORS_FILE)]
    reasons: dict[str, int] = {}
    for row in errors:
        reasons[row["field"]] = reasons.get(row["field"], 0) + 1
    samples = tables["samples"]
    if samples.num_rows == 0 and not allow_empty:
        first = "; ".join(f"{r['file']}: record {r['record']}: {r['field']}: {r['message']}" for r in errors[:3])
        shutil.rmtree(partial, ignore_errors=True)
        raise ValueError(f"{conv.name}: the conversion of {src} wrote no record ({state['items']} listed, "
                         f"{len(errors)} skipped{': ' + first if first else ''}); check --src and --split, "
                         "or pass --allow-empty")
    manifest = schema.make_manifest(
        conv.dataset,
        samples,
        image_root=str(src),
        converter=conv.name,
        converter_version=conv.version,
        source_files_sha256=state["source_files_sha256"],
        conversion=state,
        skipped=len(errors),
        **conv.manifest_extra(src),
    )
    bodies = tables["bodies"] if tables["bodies"].num_rows else None
    with schema.atomic_dataset_dir(out, f"handkit-data convert {conv.name}", inputs=[src], force=force) as tmp:
        schema.write_tables(tmp, manifest, samples, tables["instances"], bodies)
        with open(tmp / ERRORS_FILE, "w", newline="") as f:
            w = csv.DictWriter(f, ERROR_FIELDS)
            w.writeheader()
            w.writerows(errors)
    shutil.rmtree(partial, ignore_errors=True)
    return Summary(samples.num_rows, len(errors), reasons, out)

"""Where a handkit command may write: the one guard every tool that writes a folder or a file uses.

Rules (CONTRIBUTING.md, "Output rules"):

- A **folder output** (a dataset, a capture, a builder's output) may replace only a folder that is
  absent, empty, or this toolkit's own earlier output: it holds :data:`MARKER` (written into every
  folder made by :func:`atomic_output_dir`) or a handkit dataset ``manifest.json``. Anything else is
  refused with :class:`OutputError`, whose message offers ``--force``.
- A **file output** (a report table, a figure, a COCO file, an ONNX model) may overwrite only a file
  that a handkit tool wrote before: its name is listed in the folder's :data:`LEDGER`.
- An output is never the same as, inside, or (for folders) around one of the command's inputs;
  ``--force`` does not lift this.
- Writing is atomic: a temporary sibling is filled and renamed onto the target at the end; every
  failure (an exception, Ctrl-C, or SIGTERM once :func:`exit_cleanly_on_sigterm` is installed)
  removes the temporary, and a failed final rename puts the old output back.
- New folders and files get the permissions of the user's umask (not ``mkdtemp``'s 0700).
- A **run folder** of a Hydra app (train, eval, teleop) is created by Hydra, which writes its own
  ``.hydra/`` and ``*.log`` there first; :func:`claim_run_dir` refuses one that holds anything else
  not written by handkit, then marks it; :func:`discard_unused_run_dir` removes it again when the run
  failed before writing anything of its own.
"""

from __future__ import annotations

import contextlib
import datetime
import json
import os
import shutil
import signal
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path

#: written into every folder created by :func:`atomic_output_dir`
MARKER = ".handkit-output.json"
#: in a folder receiving single files: which of them handkit tools wrote
LEDGER = ".handkit-outputs.json"
FORCE_HINT = "choose a new or empty folder, or pass --force to replace it"


class OutputError(ValueError):
    """A refused output path: the message names the path and says why."""


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def normal_mode(path: str | os.PathLike, directory: bool = False) -> None:
    """Give ``path`` the permissions a plain ``open`` / ``mkdir`` would (``mkstemp`` / ``mkdtemp`` make 0600 / 0700)."""
    os.chmod(path, (0o777 if directory else 0o666) & ~_umask())


def _resolved(paths: Iterable[str | os.PathLike | None]) -> list[Path]:
    return [Path(p).expanduser().resolve() for p in paths if p is not None]


def check_not_input(out: Path, inputs: Iterable[str | os.PathLike | None], folder: bool) -> None:
    """Refuse an ``out`` that is an input, lies inside one or (``folder``: it would be replaced) holds one."""
    for inp in _resolved(inputs):
        if out == inp:
            raise OutputError(f"{out}: the output is the input {inp}; write somewhere else")
        if inp in out.parents:
            raise OutputError(f"{out}: the output lies inside the input {inp}; a command never writes into its input")
        if folder and out in inp.parents:
            raise OutputError(f"{out}: the output folder holds the input {inp}; replacing it would delete the input")


def is_own_output_dir(path: Path) -> bool:
    """True for a folder a handkit tool wrote: it holds :data:`MARKER` or a handkit dataset manifest."""
    if (path / MARKER).is_file():
        return True
    try:
        manifest = json.loads((path / "manifest.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return isinstance(manifest, dict) and "format_version" in manifest and "keypoint_convention" in manifest


def check_output_dir(out: str | os.PathLike, inputs: Iterable[str | os.PathLike | None] = (),
                     force: bool = False) -> Path:
    """The resolved ``out`` if a folder output may be written there (see the module rules), else OutputError."""
    out = Path(out).expanduser().resolve()
    check_not_input(out, inputs, folder=True)
    if out.exists() and not out.is_dir():
        raise OutputError(f"{out}: exists and is not a folder; the output must be a folder (it is never replaced)")
    if out.is_dir() and not force and any(out.iterdir()) and not is_own_output_dir(out):
        raise OutputError(f"{out}: the folder holds files no handkit tool wrote (no {MARKER} or handkit "
                          f"manifest.json); {FORCE_HINT}")
    return out


def _replace_dir(tmp: Path, out: Path) -> None:
    """Rename ``tmp`` onto ``out``; an old ``out`` is moved aside first and restored if the rename fails."""
    old = None
    if out.exists():
        old = out.with_name(f".{out.name}.old-{os.getpid()}")
        out.rename(old)
    try:
        tmp.rename(out)
    except BaseException:
        if old is not None:
            old.rename(out)
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


@contextlib.contextmanager
def atomic_output_dir(out: str | os.PathLike, tool: str, inputs: Iterable[str | os.PathLike | None] = (),
                      force: bool = False) -> Iterator[Path]:
    """Yield a temporary folder beside ``out``; when the block succeeds it gets :data:`MARKER` and
    replaces ``out`` in one rename. ``out`` is checked (:func:`check_output_dir`) before and after."""
    inputs = list(inputs)
    out = check_output_dir(out, inputs, force)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=out.parent))
    except OSError as e:
        raise OutputError(f"{out}: cannot create the output beside it in {out.parent} ({e.strerror or e})") from e
    try:
        normal_mode(tmp, directory=True)
        yield tmp
        marker = {"tool": tool, "written": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")}
        (tmp / MARKER).write_text(json.dumps(marker, indent=2) + "\n", encoding="utf-8")
        check_output_dir(out, inputs, force)
        _replace_dir(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def claim_run_dir(path: str | os.PathLike, tool: str) -> Path:
    """Mark the Hydra run folder ``path`` as ``tool``'s; OutputError if it holds files that neither
    Hydra (``.hydra/``, ``*.log``) nor a handkit tool wrote (e.g. ``hydra.run.dir`` set to a user folder)."""
    path = Path(path).expanduser().resolve()
    if path.exists() and not path.is_dir():
        raise OutputError(f"{path}: the run folder is a file; choose another hydra.run.dir")
    path.mkdir(parents=True, exist_ok=True)
    if not (path / MARKER).is_file():
        foreign = sorted(p.name for p in path.iterdir() if p.name != ".hydra" and p.suffix != ".log")
        if foreign:
            raise OutputError(f"{path}: the run folder holds files no handkit tool wrote ({', '.join(foreign[:5])}); "
                              "choose another hydra.run.dir (or hydra.sweep.dir)")
        marker = {"tool": tool, "written": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")}
        (path / MARKER).write_text(json.dumps(marker, indent=2) + "\n", encoding="utf-8")
    return path


#: what Hydra writes into a run folder's ``.hydra/`` before the app starts
HYDRA_RUN_FILES = frozenset({"config.yaml", "hydra.yaml", "overrides.yaml"})


def discard_unused_run_dir(path: str | os.PathLike, job_name: str) -> bool:
    """Remove the run folder ``path`` of a Hydra app run that failed before writing a result: it holds
    nothing but Hydra's ``.hydra/`` (:data:`HYDRA_RUN_FILES`), the app's ``<job_name>.log`` and
    :data:`MARKER`. A folder with anything else in it (a result, a user's file) is kept; True when removed."""
    path = Path(path)
    if path.is_symlink() or not path.is_dir():
        return False
    hydra_dir = path / ".hydra"
    if not {p.name for p in path.iterdir()} <= {".hydra", f"{job_name}.log", MARKER}:
        return False
    if hydra_dir.exists() and (hydra_dir.is_symlink() or not hydra_dir.is_dir()
                               or not {p.name for p in hydra_dir.iterdir()} <= HYDRA_RUN_FILES):
        return False
    shutil.rmtree(path)
    return True


def _ledger(folder: Path) -> dict[str, dict[str, str]]:
    try:
        entries = json.loads((folder / LEDGER).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return entries if isinstance(entries, dict) else {}


def is_own_output_file(path: Path) -> bool:
    """True when ``path``'s folder ledger lists it as written by a handkit tool."""
    return path.name in _ledger(path.parent)


def check_output_file(out: str | os.PathLike, inputs: Iterable[str | os.PathLike | None] = (),
                      force: bool = False) -> Path:
    """The resolved ``out`` if a file output may be written there (see the module rules), else OutputError."""
    out = Path(out).expanduser().resolve()
    check_not_input(out, inputs, folder=False)
    if out.is_dir():
        raise OutputError(f"{out}: is a folder; the output must be a file path")
    if out.exists() and not force and not is_own_output_file(out):
        raise OutputError(f"{out}: the file exists and no handkit tool wrote it (not listed in "
                          f"{out.parent / LEDGER}); choose another name, or pass --force to overwrite it")
    return out


def _record_output_file(path: Path, tool: str) -> None:
    entries = _ledger(path.parent)
    entries[path.name] = {"tool": tool}
    tmp = path.parent / f".{LEDGER}.tmp-{os.getpid()}"
    tmp.write_text(json.dumps(dict(sorted(entries.items())), indent=2) + "\n", encoding="utf-8")
    normal_mode(tmp, directory=False)
    os.replace(tmp, path.parent / LEDGER)


@contextlib.contextmanager
def atomic_output_file(out: str | os.PathLike, tool: str, inputs: Iterable[str | os.PathLike | None] = (),
                       force: bool = False, keep_partial: bool = False) -> Iterator[Path]:
    """Yield a temporary path beside ``out`` with the same suffix (writers that pick the format from
    the extension still work); on success it replaces ``out`` and is listed in the folder's ledger.
    On an error (or Ctrl-C / SIGTERM) the temporary is removed, or with ``keep_partial`` (streams
    written as they are captured) renamed into place as well, so what was written before is kept."""
    out = check_output_file(out, inputs, force)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        fd, name = tempfile.mkstemp(prefix=f".{out.stem}.tmp-", suffix=out.suffix, dir=out.parent)
    except OSError as e:
        raise OutputError(f"{out}: cannot write in {out.parent} ({e.strerror or e})") from e
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
    except BaseException:
        if keep_partial and tmp.exists():
            _finish_output_file(tmp, out, tool)
        else:
            tmp.unlink(missing_ok=True)
        raise
    try:
        _finish_output_file(tmp, out, tool)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _finish_output_file(tmp: Path, out: Path, tool: str) -> None:
    normal_mode(tmp, directory=False)
    os.replace(tmp, out)
    _record_output_file(out, tool)


def _raise_exit(signum: int, frame) -> None:
    raise SystemExit(128 + signum)


def exit_cleanly_on_sigterm() -> None:
    """Turn SIGTERM into ``SystemExit`` so that the ``except``/``finally`` cleanups above run (the
    default action kills the process without them). Call it at the start of a command's main."""
    signal.signal(signal.SIGTERM, _raise_exit)

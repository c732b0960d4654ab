"""Small I/O helpers: output paths checked before work starts, one writer per output
folder, atomic writes, JSON with numpy values, plain-text tables."""

from __future__ import annotations

import contextlib
import fcntl
import json
import math
import os
import tempfile
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mjpid.errors import ConfigError, OutputError

#: Name prefix of the empty file that proves a folder writable (deleted at once).
PROBE_PREFIX = ".mjpid-probe-"

#: The file in an output folder that its one writer holds locked (`one_writer`).
LOCK_NAME = ".lock"

#: Figure formats `--plot` accepts (what matplotlib writes from the suffix).
PLOT_SUFFIXES = (".png", ".pdf", ".svg")


def _reason(exc: OSError) -> str:
    return exc.strerror or str(exc)


@contextlib.contextmanager
def writing(path: str | Path) -> Iterator[None]:
    """Turn an OSError raised while writing `path` into a one-line `OutputError`."""
    try:
        yield
    except OSError as exc:
        raise OutputError(f"cannot write {path}: {_reason(exc)}") from None


def _check_not_under_a_file(path: Path, option: str) -> None:
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise OutputError(f"{option} {path}: {parent} is a file, not a folder")
            return


def _make_writable_folder(folder: Path, path: Path, option: str) -> None:
    """Create `folder` (and its parents) if missing, then prove a file can be made in it."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=PROBE_PREFIX, dir=folder)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise OutputError(f"{option} {path}: cannot write in {folder}: {_reason(exc)}") from None


def check_output_file(
    path: str | Path,
    option: str = "output",
    *,
    suffixes: Sequence[str] | None = None,
    default_suffix: str | None = None,
) -> Path:
    """Check, before any work starts, that a file can be written at `path`; the path to write.

    suffixes: the accepted extensions (lower case, e.g. PLOT_SUFFIXES); None accepts any.
    default_suffix: appended to a path without an extension (what matplotlib would do),
    so the returned path is the one that will be written. Missing parent folders are
    created. Raises `OutputError` (one line, naming `option`) when the path is a
    directory, lies under a file, or its folder is not writable.
    """
    path = Path(path)
    if path.is_dir():
        raise OutputError(f"{option} {path} is a directory; give a file name")
    if default_suffix and not path.suffix:
        path = path.with_name(path.name + default_suffix)
        if path.is_dir():
            raise OutputError(f"{option} {path} is a directory; give a file name")
    if suffixes is not None and path.suffix.lower() not in suffixes:
        got = f"'{path.suffix}'" if path.suffix else "no extension"
        allowed = ", ".join(suffixes[:-1]) + " or " if len(suffixes) > 1 else ""
        raise OutputError(f"{option} must end in {allowed}{suffixes[-1]}, got {got} ({path})")
    _check_not_under_a_file(path, option)
    _make_writable_folder(path.parent, path, option)
    return path


def check_output_dir(path: str | Path, option: str = "--out") -> Path:
    """Check, before any work starts, that `path` is (or can be made) a writable folder.

    Creates it (and its parents) when missing. Raises `OutputError` (one line) when it is
    a file, lies under a file, or cannot be written.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise OutputError(f"{option} {path} is a file, not a folder")
    _check_not_under_a_file(path, option)
    _make_writable_folder(path, path, option)
    return path


@contextlib.contextmanager
def one_writer(folder: str | Path, what: str) -> Iterator[Path]:
    """Hold `folder` (created if missing) as its only writer for the duration: an exclusive
    flock on FOLDER/.lock, which records the holder's pid (a lock held for under
    `PROBE_GRACE_S`, as `writer_of` holds it, is waited out; a longer one is refused).
    The kernel drops the lock when the process ends, however it ends, so a killed writer
    leaves nothing to clean up. `what` names the command in the refusal: a one-line `ConfigError` saying
    another `what` is writing the folder when another process holds it."""
    folder = Path(folder)
    lock_path = folder / LOCK_NAME
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd = os.open(lock_path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o666)
    except OSError as exc:
        raise ConfigError(f"cannot use {folder} as an output folder: {_reason(exc)}") from None
    try:
        try:
            _lock_exclusive(fd)
        except BlockingIOError:
            raise ConfigError(
                f"{folder} is in use by another {what} (pid {_holder(fd)}); wait for it to end "
                "or choose another folder"
            ) from None
        except OSError as exc:  # e.g. a file system without locks
            raise ConfigError(f"cannot lock {lock_path}: {_reason(exc)}") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield folder
    finally:
        os.close(fd)  # closing the last descriptor drops the flock


#: How long `one_writer` retries a held lock before refusing, s: a `writer_of` probe holds
#: it for microseconds, a writer for its whole run.
PROBE_GRACE_S = 0.5


def _lock_exclusive(fd: int, grace_s: float = PROBE_GRACE_S) -> None:
    """Take an exclusive flock on fd, retrying for grace_s while another holds it;
    BlockingIOError if it is still held then."""
    deadline = time.monotonic() + grace_s
    while True:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return
        except BlockingIOError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.01)


def writer_of(folder: str | Path) -> str | None:
    """The pid of the process holding `folder` through `one_writer` now ("unknown" if it
    wrote none), or None when no process holds it. Probes with a shared lock taken and
    dropped at once; a writer starting in that instant waits it out (`PROBE_GRACE_S`)."""
    lock_path = Path(folder) / LOCK_NAME
    try:
        fd = os.open(lock_path, os.O_RDONLY | os.O_CLOEXEC)
    except OSError:
        return None  # never held, or not readable: nothing holds it through one_writer
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            return _holder(fd)
        except OSError:
            return None
        fcntl.flock(fd, fcntl.LOCK_UN)
        return None
    finally:
        os.close(fd)


def _holder(fd: int) -> str:
    """The pid the lock's holder wrote (it writes just after taking the lock: give it a
    moment), or "unknown"."""
    deadline = time.monotonic() + 1.0
    while True:
        holder = os.pread(fd, 32, 0).decode(errors="replace").strip()
        if holder or time.monotonic() > deadline:
            return holder or "unknown"
        time.sleep(0.01)


def read_json_file(path: str | Path, what: str) -> Any:
    """The JSON value in the input file `path`; a one-line `ConfigError` naming `what`
    (e.g. "config file") when it is missing, unreadable, not UTF-8 text or not JSON."""
    path = Path(path)
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"{what} not found: {path}") from None
    except OSError as exc:
        raise ConfigError(f"cannot read {what} {path}: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{what} {path} is not text (not UTF-8)") from None
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{what} {path} is not valid JSON: {exc}") from None


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write `data` to `path` via a temporary file in the same folder and a rename.

    A reader (or a crash) never sees a half-written file. The file gets the permissions
    of any other file the user creates (0666 less the umask), not mkstemp's 0600.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.chmod(tmp, 0o666 & ~_umask())
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_savefig(fig, path: str | Path, **kwargs) -> None:
    """`fig.savefig(path, **kwargs)` through a temporary file in the same folder and a
    rename, so `path` is never a half-written figure. The format is `path`'s suffix."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        os.chmod(tmp, 0o666 & ~_umask())
        fig.savefig(tmp, format=path.suffix.lstrip(".").lower() or "png", **kwargs)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_text(path: str | Path, text: str) -> None:
    """Atomically write `text` (UTF-8) to `path`; `OutputError` if it cannot."""
    with writing(path):
        atomic_write_bytes(path, text.encode())


def _umask() -> int:
    """The process's umask (reading it means setting it: put it straight back)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def to_jsonable(obj: Any) -> Any:
    """Convert numpy scalars/arrays (and nested containers) to plain JSON types."""
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        value = float(obj)
        return value if math.isfinite(value) else None
    if isinstance(obj, Path):
        return str(obj)
    return obj


def write_json(path: str | Path, obj: Any) -> None:
    """Atomically write `obj` as indented JSON (NaN/inf become null); `OutputError` if it cannot."""
    text = json.dumps(to_jsonable(obj), indent=2, allow_nan=False)
    with writing(path):
        atomic_write_bytes(path, (text + "\n").encode())


def format_value(value: Any) -> str:
    """A compact human-readable rendering of a table cell."""
    if isinstance(value, bool | np.bool_):
        return "yes" if value else "no"
    if isinstance(value, int | np.integer):
        return str(int(value))
    if isinstance(value, float | np.floating):
        v = float(value)
        if not math.isfinite(v):
            return str(v)
        if v == 0.0:
            return "0"
        if abs(v) >= 1e4 or abs(v) < 1e-3:
            return f"{v:.3e}"
        return f"{v:.4g}"
    return str(value)


def format_table(rows: Sequence[Sequence[Any]], headers: Sequence[str]) -> str:
    """Render rows as an aligned plain-text table with a header rule."""
    cells = [[format_value(v) for v in row] for row in rows]
    widths = [len(h) for h in headers]
    for row in cells:
        widths = [max(w, len(c)) for w, c in zip(widths, row, strict=True)]
    line = "  ".join(h.ljust(w) for h, w in zip(headers, widths, strict=True))
    rule = "  ".join("-" * w for w in widths)
    body = ["  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)) for row in cells]
    return "\n".join([line, rule, *body])

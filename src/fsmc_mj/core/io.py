"""Every file the package writes, and every place it writes into, goes through here.

A file appears under its final name only complete: it is written beside it (``NAME``
+ ``.part``), flushed and fsynced, then renamed, and the directory entry is fsynced.
`write_atomic` does this for a file written at once; the MCAP and Rerun recorders,
which stream a file over a whole run, open it with `create_part` and finish it with
`commit` (or `commit_path`, for a file another library wrote).

`open_for_writing` is the one call that opens a file for writing, so that a full or
read-only disk (``ENOSPC``, ``EROFS``) can be simulated for every writer at once. A
failed write leaves no ``.part`` behind, except a recorder's, kept for
``fsmc-mj recover``.

`output_dir` and `output_file` prepare the places a command writes to (creating
missing folders, with parents) and turn what cannot be written into a `UserError`.
A path that exists must be a regular file, or a symlink to one: the rename would
replace a device, FIFO or socket by a regular file, so they are refused; a symlink
is written through (its target is replaced, the link stays). `distinct` refuses a
command whose outputs name its input or each other.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import stat
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import IO

from fsmc_mj.core.errors import UserError

__all__ = [
    "PART",
    "commit",
    "commit_path",
    "create_part",
    "discard",
    "distinct",
    "json_text",
    "jsonable",
    "open_for_reading",
    "open_for_writing",
    "output_dir",
    "output_file",
    "start_part",
    "write_atomic",
    "writing",
]

#: Suffix of a file being written, until it is renamed to its final name.
PART = ".part"


def open_for_writing(path: Path, mode: str = "wb") -> IO[bytes]:
    """Open ``path`` in a binary writing ``mode`` (``wb``, ``xb``, ``ab``)."""
    return open(path, mode)


def start_part(path: Path) -> None:
    """Create (or empty) ``path`` for a writer that is not ours (Rerun's file sink),
    so that a disk that cannot take it fails here, as an `OSError`."""
    open_for_writing(path).close()


def open_for_reading(path: Path) -> IO[bytes]:
    """``path`` opened in binary for reading; a missing file, a directory or a read
    error is a `UserError` naming it."""
    try:
        return open(path, "rb")
    except FileNotFoundError:
        raise UserError("no such file", file=str(path)) from None
    except IsADirectoryError:
        raise UserError("is a directory, not a file", file=str(path)) from None
    except OSError as exc:
        raise UserError(f"cannot read: {exc.strerror}", file=str(path)) from None


def _sync_dir(directory: Path) -> None:
    # A rename is durable only once the directory entry is on disk.
    fd = os.open(directory, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def commit(file: IO[bytes], final: Path) -> None:
    """flush, fsync and close ``file``, rename it to ``final`` and fsync the directory.

    On failure the file is closed and kept (a recorder's part stays for ``recover``).
    """
    try:
        file.flush()
        os.fsync(file.fileno())
    finally:
        file.close()
    os.replace(file.name, final)
    _sync_dir(Path(final).parent)


def commit_path(part: Path, final: Path) -> None:
    """`commit` a file that another writer (Rerun's file sink) wrote and closed."""
    commit(open_for_writing(part, "ab"), final)


def discard(file: IO[bytes]) -> None:
    """Close and delete ``file`` (a part that must not stay); never raises."""
    with contextlib.suppress(OSError):
        file.close()
    with contextlib.suppress(OSError):
        os.unlink(file.name)


def _target(path: Path) -> Path:
    """The file a write to ``path`` replaces: ``path``, or the file its symlinks lead
    to; `UserError` when that exists and is not a regular file."""
    path = Path(path)
    with contextlib.suppress(OSError):  # missing (or a dangling link): a new file
        mode = path.stat().st_mode  # through symlinks, /dev/stdout's too
        if not (stat.S_ISREG(mode) or stat.S_ISDIR(mode)):
            raise UserError("is not a regular file (a device, FIFO or socket); "
                            "give a file path", file=str(path))
    return Path(os.path.realpath(path)) if path.is_symlink() else path


def write_atomic(path: Path, data: str | bytes) -> Path:
    """Write ``data`` (text as UTF-8) to ``path``: never half a file under ``path``, and
    no ``.part`` left when it fails.

    A symlink ``path`` is written through: the file it leads to is replaced.

    Returns
    -------
    Path
        The file written (``path``, or the target of the symlink ``path``).

    Raises
    ------
    OSError
        What the disk said (e.g. ``ENOSPC``, ``EROFS``); ``path`` is left as it was.
    UserError
        ``path`` exists and is not a regular file.
    """
    path = _target(path)
    raw = data.encode() if isinstance(data, str) else data
    file = open_for_writing(path.with_name(path.name + PART))
    try:
        file.write(raw)
        commit(file, path)
    except BaseException:
        discard(file)
        raise
    return path


def create_part(directory: Path, stem: str, suffix: str,
                part_suffix: str = PART) -> tuple[Path, IO[bytes]]:
    """A final path ``stem[-k]suffix`` that exists nowhere yet, and its part file
    (final path + ``part_suffix``), created exclusively so that no writer overwrites
    another's."""
    for counter in range(10_000):
        final = directory / (f"{stem}{suffix}" if counter == 0 else f"{stem}-{counter}{suffix}")
        if final.exists():
            continue
        try:
            return final, open_for_writing(final.with_name(final.name + part_suffix), "xb")
        except FileExistsError:
            continue
    raise FileExistsError(f"no free file name for {stem!r} in {directory}")


@contextlib.contextmanager
def writing(what: str, where: Path) -> Iterator[None]:
    """Turn an `OSError` of the block into a `UserError`: ``what`` failed, naming the
    file the system named (else ``where``)."""
    try:
        yield
    except OSError as exc:
        raise UserError(f"cannot write {what}: {exc.strerror or exc}",
                        file=str(exc.filename or where)) from None


def output_dir(path: Path) -> Path:
    """The directory ``path``, created with its parents if missing, checked writable.

    Raises
    ------
    UserError
        ``path`` (or a parent) is a file, or cannot be created or written.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise UserError("is a file, not a directory", file=str(path))
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        reason = "a parent is a file" if isinstance(exc, FileExistsError | NotADirectoryError) \
            else exc.strerror
        raise UserError(f"cannot create the directory: {reason}", file=str(path)) from None
    probe = path / f".fsmc-mj-write-test-{os.getpid()}"
    try:
        open_for_writing(probe, "xb").close()
    except OSError as exc:
        raise UserError(f"directory is not writable: {exc.strerror}", file=str(path)) from None
    probe.unlink()
    return path


def output_file(path: Path) -> Path:
    """The file ``path`` to be written: not a directory, not a device, FIFO or socket,
    its folder made by `output_dir`.

    Returns
    -------
    Path
        ``path``, or for a symlink the file it leads to (the file a write replaces).

    Raises
    ------
    UserError
        ``path`` is a directory or not a regular file, or its folder cannot be created
        or written.
    """
    path = Path(path)
    if path.is_dir():
        raise UserError("is a directory, not a file", file=str(path))
    path = _target(path)
    output_dir(path.parent)
    return path


def _same(a: Path, b: Path) -> bool:
    if os.path.realpath(a) == os.path.realpath(b):
        return True
    try:
        return a.samefile(b)  # hard links
    except OSError:
        return False


def distinct(inputs: Mapping[str, Path], outputs: Mapping[str, Path]) -> None:
    """Refuse outputs that name one of the ``inputs`` or one another.

    Parameters
    ----------
    inputs, outputs
        What the command calls each path (an option, "the log") → the path.

    Raises
    ------
    UserError
        Naming the two that are the same file.
    """
    seen: list[tuple[str, Path]] = []
    for what, path in outputs.items():
        for other, source in inputs.items():
            if _same(Path(path), Path(source)):
                raise UserError(f"{what} would overwrite {other}", file=str(path))
        for other, earlier in seen:
            if _same(Path(path), earlier):
                raise UserError(f"{other} and {what} name the same file", file=str(path))
        seen.append((what, Path(path)))


def json_text(value: object) -> str:
    """``value`` as the strict JSON text every ``--json`` output and report.json hold
    (`jsonable`; anything else JSON has no type for, such as a path, as its string)."""
    return json.dumps(jsonable(value), indent=2, allow_nan=False, default=str) + "\n"


def jsonable(value: object) -> object:
    """``value`` for strict JSON: nan → null, ±inf → "inf"/"-inf"."""
    if isinstance(value, dict):
        return {k: jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None if math.isnan(value) else ("inf" if value > 0 else "-inf")
    return value

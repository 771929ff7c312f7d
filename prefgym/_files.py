"""Writing files so that a crash leaves either the old file or the new one, never half,
appending records that are on disk when the call returns, and the short hash that keys a
stored result by its recipe."""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
import secrets
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

from prefgym._validation import as_path


@contextlib.contextmanager
def replaced_atomically(path: str | Path) -> Iterator[Path]:
    """A temporary path beside ``path``; when the block succeeds it is fsynced and renamed
    onto ``path`` (an error removes it and leaves ``path`` as it was)."""
    path = Path(path)
    temporary = path.with_name(f".{path.name}.{secrets.token_hex(6)}.tmp")
    # Created like any new file (mode 0o666 less the umask), never over an existing one.
    os.close(os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
    try:
        yield temporary
        with temporary.open("rb") as written:
            os.fsync(written.fileno())
        os.replace(temporary, path)
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise
    sync_directory(path.parent)  # make the rename itself durable


def sync_directory(path: str | Path) -> None:
    """Make new entries of directory ``path`` (a created or renamed file) durable (POSIX;
    nothing elsewhere)."""
    if os.name != "posix":
        return
    descriptor = os.open(path, os.O_RDONLY)
    try:
        os.fsync(descriptor)
    finally:
        os.close(descriptor)


def append_json_line(handle: IO[Any], record: Any) -> None:
    """Append ``record`` as one JSON line to an open file (text or binary) and make it
    durable before returning. Where that fails (a full disk), the file is cut back to its
    length before: no part of the line stays in it — and none arrives later from a buffer
    when the handle is unbuffered (``buffering=0``), as a session journal's is."""
    line = json.dumps(record) + "\n"
    size = os.fstat(handle.fileno()).st_size
    try:
        if isinstance(handle, io.TextIOBase):
            handle.write(line)
        else:
            data = memoryview(line.encode())
            while data:  # a raw file may take part of it at a time
                data = data[handle.write(data) or 0:]
        handle.flush()
        os.fsync(handle.fileno())
    except OSError:
        os.ftruncate(handle.fileno(), size)
        raise


def lock_file(handle: IO[Any], *, wait: bool = False) -> bool:
    """Lock ``handle``'s file for this process alone (``flock``, released when the handle is
    closed): True once it is locked, False when another process holds it — or with ``wait``,
    wait until it lets go (then True). POSIX-only: ``fcntl`` is imported here, in the call,
    so that importing prefgym works anywhere (elsewhere the call raises ImportError)."""
    import fcntl

    try:
        fcntl.flock(handle, fcntl.LOCK_EX | (0 if wait else fcntl.LOCK_NB))
    except BlockingIOError:
        return False
    return True


def make_folder(folder: str | Path, name: str) -> Path:
    """``folder``, created with its parents if missing, or a ValueError naming ``name``: a
    file stands there, or it cannot be made."""
    folder = as_path(folder, name)  # Path(None) was "expected str, bytes or os.PathLike"
    if folder.exists() and not folder.is_dir():
        raise ValueError(f"{name}: {str(folder)!r} is a file, not a folder")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise ValueError(f"{name}: cannot create {str(folder)!r} ({error.strerror})") from None
    return folder


def unwritable(path: str | Path, name: str, error: OSError, *, folder: bool = True
               ) -> ValueError:
    """The ValueError naming ``name`` of a folder (or with ``folder=False`` a file) that
    refused a write with ``error``: ``name: cannot write into 'path' (strerror)``, or
    ``name: cannot write 'path' (strerror)``."""
    return ValueError(f"{name}: cannot write {'into ' if folder else ''}{str(path)!r} "
                      f"({error.strerror})")


def check_writable(folder: str | Path, name: str) -> None:
    """A ValueError naming ``name`` unless a file can be created in ``folder`` — the only
    sure test (permissions, a read-only or immutable folder), made before any work."""
    try:
        tempfile.TemporaryFile(dir=folder).close()
    except OSError as error:
        raise unwritable(folder, name, error) from None


def recipe_digest(recipe: Any) -> str:
    """A short hash of the JSON-able ``recipe`` (keys sorted, so their order does not
    count): what keys a stored result by all that made it — ``prefgym compare``'s
    configuration in its folder, a built pool's cache file."""
    return hashlib.sha256(json.dumps(recipe, sort_keys=True).encode()).hexdigest()[:16]


def write_text_atomically(path: str | Path, text: str) -> None:
    """Replace ``path``'s contents with ``text`` (UTF-8) in one step."""
    with replaced_atomically(path) as temporary:
        temporary.write_text(text, encoding="utf-8")

"""Safe files (private): atomic no-clobber outputs, regular-file inputs, directory locks.

Outputs are written to a hidden temporary sibling named ``.<name>.<random><suffix>.part``
(for a name too long to take that within the 255 bytes a file name may have, its start
and a hash of it: ``.<start>~<hash>.<random>.part``) and moved into place only when
complete: with ``os.link`` when an existing file must not be replaced (the link fails
if the name appeared meanwhile, so nothing is ever clobbered), with ``os.replace`` when
overwriting is allowed, and only ever over a regular file (never a device, FIFO, socket
or directory). The temporaries in flight are registered, so a
signal handler can remove them (`remove_temporaries`).
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import os
import socket
import stat
import tempfile
import threading
import time
from collections.abc import Iterable
from pathlib import Path

from ..exceptions import OutputExistsError, OutputLockedError, UnsafePathError

__all__ = ["atomic_output", "check_output", "names_directory", "output_in_directory",
           "check_input", "check_distinct",
           "remove_temporaries", "directory_lock", "check_text_header", "LOCK_NAME",
           "TEMPORARY_PATTERN", "MAX_HEADER_BYTES", "temporary_affixes", "NAME_MAX"]

#: Largest header (the ``#`` lines of an ECSV table) a table file may have: a table's
#: header describes its columns in a few kilobytes; astropy parses a huge one slowly.
MAX_HEADER_BYTES = 4 * 2**20

#: Name of the lock file of an output directory (``colorcal batch``).
LOCK_NAME = ".colorcal.lock"
#: Glob pattern of the temporaries an interrupted write may leave (``SIGKILL``).
TEMPORARY_PATTERN = ".*.part"

_TEMPORARIES: set[str] = set()
_TEMPORARIES_LOCK = threading.Lock()


def _kind(mode: int) -> str:
    for test, name in ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO (named pipe)"),
                       (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                       (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return "not a regular file"


def check_input(path: str | os.PathLike, *, what: str = "input") -> Path:
    """Return ``path`` as a Path after checking it is an existing regular file.

    Raises `FileNotFoundError` when it does not exist and `UnsafePathError` when it is a
    directory, FIFO, device or socket (reading ``/dev/zero`` grows without bound, a FIFO
    blocks).
    """
    if str(path) == "":
        raise UnsafePathError(f"the {what} path is empty; give a file name")
    path = Path(path)
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: no such file; check the path") from None
    except OSError as exc:
        raise OSError(f"{path}: cannot be read ({exc.strerror})") from None
    if not stat.S_ISREG(mode):
        raise UnsafePathError(f"{path}: the {what} is {_kind(mode)}, not a regular file; "
                              "give a file")
    return path


def check_text_header(path: str | os.PathLike, *, limit: int = MAX_HEADER_BYTES) -> None:
    """Refuse a text table whose leading ``#`` header lines exceed ``limit`` bytes
    (`UnsafePathError`), without reading more than that."""
    size = 0
    with open(path, "rb") as fh:
        for line in fh:
            if not line.startswith(b"#"):
                return
            size += len(line)
            if size > limit:
                raise UnsafePathError(
                    f"{path}: its header is larger than {limit // 2**20} MiB (a table's "
                    "header describes its columns in a few kB); not a table this package "
                    "reads")


def names_directory(path) -> bool:
    """Whether the path as typed ends with a separator (``out/``): a directory."""
    text = os.fspath(path) if isinstance(path, (str, os.PathLike)) else ""
    return isinstance(text, str) and text.endswith(tuple(s for s in (os.sep, os.altsep) if s))


def output_in_directory(path: str | os.PathLike, name: str, *, what: str = "output") -> str:
    """``path`` unchanged, or, when it ends with a separator (``out/``: a directory),
    ``name`` inside that directory, which must exist (`FileNotFoundError`; a file there:
    `UnsafePathError`).

    Examples
    --------
    >>> from specutils_colorcal._utils.files import output_in_directory
    >>> directory = getfixture("tmp_path")
    >>> output_in_directory(f"{directory}/", "frame.asdf") == f"{directory}/frame.asdf"
    True
    >>> output_in_directory("night.asdf", "frame.asdf")
    'night.asdf'
    >>> output_in_directory(f"{directory}/new/", "frame.asdf")
    Traceback (most recent call last):
    ...
    FileNotFoundError: output .../new/: no such directory (a name ending with '/' is a \
directory, written into as .../new/frame.asdf); create it first, or give a file name
    """
    if not names_directory(path):
        return os.fspath(path)
    text = os.fspath(path)
    inside = os.path.join(text, name)
    if not os.path.lexists(text):
        raise FileNotFoundError(f"{what} {text}: no such directory (a name ending with "
                                f"'{text[-1]}' is a directory, written into as {inside}); "
                                "create it first, or give a file name")
    if not os.path.isdir(text):
        raise UnsafePathError(f"{what} {text}: ends with '{text[-1]}' (a directory) but is "
                              f"{_kind(os.stat(text).st_mode)}; give a directory or drop "
                              f"the '{text[-1]}'")
    return inside


def check_output(path: str | os.PathLike, *, overwrite: bool) -> Path:
    """Return ``path`` as a Path after checking it may be written.

    Raises `OutputExistsError` if it exists and ``overwrite`` is false,
    `UnsafePathError` if it exists and is not a regular file (even with ``overwrite``),
    is empty or ends with a separator (``out/`` names a directory), and
    `FileNotFoundError`/`PermissionError`/`UnsafePathError` naming the directory when
    it is missing, not writable or not a directory.
    """
    if str(path) == "":
        raise UnsafePathError("the output path is empty; give a file name")
    if names_directory(path):
        raise UnsafePathError(f"{os.fspath(path)} ends with '{os.fspath(path)[-1]}': it names "
                              "a directory, not a file; give a file name inside it")
    path = Path(path)
    try:
        mode = os.stat(path).st_mode
    except (FileNotFoundError, NotADirectoryError):
        mode = None
    if mode is not None and not stat.S_ISREG(mode):
        raise UnsafePathError(f"{path} is {_kind(mode)}: only a regular file may be "
                              "written or replaced; choose a file name")
    if mode is not None and not overwrite:
        raise OutputExistsError(f"{path} exists; pass overwrite=True (--overwrite) to replace it")
    parent = path.parent if str(path.parent) else Path(".")
    if parent.exists() and not parent.is_dir():
        raise UnsafePathError(f"output directory {parent} is a file, not a directory; "
                              "choose another path")
    if not parent.is_dir():
        raise FileNotFoundError(f"output directory {parent} does not exist; create it first")
    if not os.access(parent, os.W_OK):
        raise PermissionError(f"output directory {parent} is not writable")
    return path


def _identity(path: str) -> tuple:
    try:
        st = os.stat(path)
        return ("inode", st.st_dev, st.st_ino)
    except OSError:
        return ("path", os.path.normcase(os.path.realpath(path)))


def check_distinct(inputs: Iterable[tuple[str, str | os.PathLike | None]],
                   outputs: Iterable[tuple[str, str | os.PathLike | None]]) -> None:
    """Refuse an output that resolves to an input or to another output.

    ``inputs`` and ``outputs`` are ``(label, path)`` pairs (``None`` paths are skipped);
    paths are compared after resolving symbolic links, and existing files by device
    and inode (so a hard link counts as the same file). Raises `UnsafePathError`
    naming both.
    """
    seen: dict[tuple, tuple[str, str]] = {}
    for label, path in inputs:
        if path is not None and str(path) != "":
            path = os.fspath(path)
            for key in (_identity(path), ("path", os.path.normcase(os.path.realpath(path)))):
                seen.setdefault(key, (label, path))
    for label, path in outputs:
        if path is None or str(path) == "":
            continue
        key = _identity(os.fspath(path))
        keys = {key, ("path", os.path.normcase(os.path.realpath(os.fspath(path))))}
        for k in keys:
            if k in seen:
                other_label, other = seen[k]
                role = "an output" if other_label.startswith("output") else "an input"
                raise UnsafePathError(
                    f"{label} {os.fspath(path)} is the same file as {role} ({other_label} "
                    f"{other}): colorcal never writes over its inputs or writes one file "
                    "twice; choose another name")
        for k in keys:
            seen[k] = (f"output {label}", os.fspath(path))


def remove_temporaries() -> int:
    """Remove the temporaries of the writes in flight (from a signal handler); their
    number."""
    with _TEMPORARIES_LOCK:
        pending = list(_TEMPORARIES)
        _TEMPORARIES.clear()
    removed = 0
    for tmp in pending:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
            removed += 1
    return removed


def _publish(tmp: str, path: Path, *, overwrite: bool) -> None:
    """Move the finished ``tmp`` to ``path``: never over an existing file unless
    ``overwrite``, and never over anything but a regular file."""
    if overwrite:
        check_output(path, overwrite=True)
        os.replace(tmp, path)
        return
    try:
        os.link(tmp, path)  # fails if path exists: no check-then-rename race
    except FileExistsError:
        raise OutputExistsError(f"{path} exists (created meanwhile by another process); "
                                "pass overwrite=True (--overwrite) to replace it") from None
    except OSError as exc:  # a filesystem without hard links (FAT, some network mounts)
        if exc.errno not in (errno.EPERM, errno.EOPNOTSUPP, errno.ENOTSUP, errno.EXDEV,
                             errno.EMLINK, errno.ENOSYS):
            raise
        try:
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        except FileExistsError:
            raise OutputExistsError(f"{path} exists (created meanwhile by another "
                                    "process); pass overwrite=True (--overwrite) to "
                                    "replace it") from None
        os.close(fd)
        os.replace(tmp, path)
    else:
        os.unlink(tmp)


#: Characters `tempfile.mkstemp` puts between a temporary's prefix and suffix.
_RANDOM_CHARACTERS = 8
#: Longest file name (bytes) most filesystems take (ext4, XFS, btrfs, APFS, NTFS).
NAME_MAX = 255


def _name_max(directory: Path) -> int:
    try:
        return min(NAME_MAX, int(os.pathconf(directory, "PC_NAME_MAX")))
    except (AttributeError, OSError, ValueError):
        return NAME_MAX


def _cut(text: str, limit: int) -> str:
    """The longest start of ``text`` whose file-system encoding fits ``limit`` bytes
    (not ending inside a UTF-8 character)."""
    data = os.fsencode(text)[:max(limit, 0)]
    for drop in range(4):  # a UTF-8 character has at most 4 bytes
        try:
            return data[:len(data) - drop].decode("utf-8")
        except UnicodeDecodeError:
            continue
    return os.fsdecode(data)  # not UTF-8 at all: the bytes as they are


def temporary_affixes(name: str, *, name_max: int = NAME_MAX) -> tuple[str, str]:
    """The prefix and suffix of the temporary of an output ``name``:
    ``.<name>.`` and ``<suffix>.part``, or, when that would not fit ``name_max`` bytes
    with the random part, ``.<start of name>~<hash>.`` and ``.part``; always matching
    `TEMPORARY_PATTERN`.

    Examples
    --------
    >>> from specutils_colorcal._utils.files import temporary_affixes
    >>> temporary_affixes("sol.asdf")
    ('.sol.asdf.', '.asdf.part')
    >>> prefix, suffix = temporary_affixes("s" * 246 + ".asdf")
    >>> len(prefix + "12345678" + suffix) <= 255, suffix
    (True, '.part')
    """
    prefix, suffix = f".{name}.", os.path.splitext(name)[1] + ".part"
    room = name_max - _RANDOM_CHARACTERS
    if len(os.fsencode(prefix + suffix)) <= room:
        return prefix, suffix
    digest = hashlib.sha256(os.fsencode(name)).hexdigest()[:12]
    suffix = ".part"
    start = _cut(name, room - len(suffix) - len(digest) - 3)
    return f".{start}~{digest}.", suffix


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike, *, overwrite: bool = False):
    """Context manager yielding a temporary path that is moved to ``path`` on success.

    On any exception (and on a signal the command line turns into one) the temporary
    file is removed and ``path`` is untouched, so an interrupted write never leaves a
    half-written output. Without ``overwrite`` an existing ``path`` is refused before
    and, should it appear meanwhile, after the body (`OutputExistsError`).
    """
    path = check_output(path, overwrite=overwrite)
    prefix, suffix = temporary_affixes(path.name, name_max=_name_max(path.parent))
    fd, tmp = tempfile.mkstemp(prefix=prefix, suffix=suffix, dir=path.parent)
    os.close(fd)
    os.unlink(tmp)  # writers such as asdf and astropy refuse an existing file
    with _TEMPORARIES_LOCK:
        _TEMPORARIES.add(tmp)
    try:
        yield tmp
        _publish(tmp, path, overwrite=overwrite)
    finally:
        with _TEMPORARIES_LOCK:
            _TEMPORARIES.discard(tmp)
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)


def _read_lock(lock: Path) -> tuple[int | None, str]:
    """The PID and host a lock's holder wrote into it (None, "" when unreadable)."""
    try:
        text = lock.read_text(encoding="utf-8", errors="replace")[:200]
    except OSError:
        return None, ""
    parts = text.split()
    try:
        pid = int(parts[0]) if parts else None
    except ValueError:
        pid = None
    return pid, parts[1] if len(parts) > 1 else ""


def _write_holder(lock: Path, content: str) -> None:
    """Write the holder's PID and host into the (held) lock file, for the message a
    refused process shows; best effort (Windows locks the file's first byte)."""
    flags = os.O_WRONLY | getattr(os, "O_NOFOLLOW", 0)
    with contextlib.suppress(OSError):
        fd = os.open(lock, flags)
        try:
            os.ftruncate(fd, 0)
            os.write(fd, content.encode("utf-8"))
        finally:
            os.close(fd)


@contextlib.contextmanager
def directory_lock(directory: str | os.PathLike):
    """Hold an operating-system lock on ``directory/.colorcal.lock`` while the body runs.

    The lock is `filelock.FileLock` (``flock`` on Unix, ``LockFileEx`` on Windows):
    the operating system releases it when its process ends, however it ends, so a lock
    left by a crashed or killed run never blocks the next one (no stale-lock takeover
    is needed). The holder writes its PID and host into the file. Another process or
    thread is refused at once with `OutputLockedError` naming that PID; the file is
    removed on release.
    """
    from filelock import FileLock, Timeout

    lock = Path(directory) / LOCK_NAME
    holder = FileLock(lock, timeout=0)
    try:
        holder.acquire()
    except Timeout:
        pid, lock_host = _read_lock(lock)
        try:
            since = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(lock.stat().st_mtime))
        except OSError:
            since = "an unknown time"
        who = f"PID {pid} on {lock_host or 'an unknown host'}" if pid else "another process"
        raise OutputLockedError(
            f"{directory} is in use by another colorcal run ({who}, since {since}); "
            "wait for it to finish or stop it (its lock is released when that process "
            "ends)") from None
    try:
        _write_holder(lock, f"{os.getpid()} {socket.gethostname()}\n")
        yield lock
    finally:
        try:
            # removed while still held: a process that opened the file before the removal
            # and locks it after the release finds it unlinked and does not count it held
            with contextlib.suppress(OSError):
                os.unlink(lock)
        finally:
            holder.release()

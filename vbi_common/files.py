"""Writing result files so that nothing half-written is ever left behind."""

from __future__ import annotations

import contextlib
import fcntl
import os
import tempfile
from pathlib import Path

from vbi_common.errors import InputError


@contextlib.contextmanager
def atomic_output(path: str | Path):
    """Yield a temporary path beside ``path``; on success it replaces ``path``, on any error it is removed."""
    path = Path(path)
    handle, temporary = tempfile.mkstemp(suffix=path.suffix, dir=path.parent, prefix=f".{path.stem}-")
    os.close(handle)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(temporary, 0o666 & ~umask)
    try:
        yield Path(temporary)
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise


def lock_path(path: str | Path) -> Path:
    """The lock file that guards ``path`` (beside it, hidden)."""
    path = Path(path)
    return path.parent / f".{path.name}.lock"


class OutputBusy(InputError):
    """Another process holds the output's lock."""


class OutputLock:
    """An exclusive advisory lock (``flock``) on an output path, held by the one process that writes it.

    A second writer is refused at once with :class:`OutputBusy` naming the holder's pid. The lock file is
    removed on release; a writer that locked a file another writer has just removed notices (different inode)
    and tries again, so two writers never both hold the path."""

    def __init__(self, path: str | Path, option: str = "output"):
        self.path = Path(path)
        self.file = lock_path(self.path)
        while True:
            handle = open(self.file, "a+")
            try:
                fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                handle.seek(0)
                holder = handle.read().strip() or "unknown"
                handle.close()
                raise OutputBusy(f"{option}: {self.path} is being written by another run (pid {holder}); "
                                 "choose another path or wait for it to finish") from None
            try:
                same = os.stat(self.file).st_ino == os.fstat(handle.fileno()).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            handle.close()
        handle.truncate(0)
        handle.write(str(os.getpid()))
        handle.flush()
        self._handle = handle

    def release(self) -> None:
        if self._handle is None:
            return
        self.file.unlink(missing_ok=True)
        fcntl.flock(self._handle, fcntl.LOCK_UN)
        self._handle.close()
        self._handle = None

    def __enter__(self) -> OutputLock:
        return self

    def __exit__(self, *exc) -> None:
        self.release()


def incomplete_path(path: str | Path) -> Path:
    """Where the valid but incomplete output of a run that did not finish goes: ``NAME.incomplete.SUFFIX``
    beside ``path``, so that ``path`` itself only ever holds a complete output."""
    path = Path(path)
    return path.with_name(f"{path.stem}.incomplete{path.suffix}")


def recording_path(path: str | Path, pid: int | None = None) -> Path:
    """The file a writer appends to until it closes: ``NAME.recording-PID.SUFFIX`` beside ``path``."""
    path = Path(path)
    return path.with_name(f"{path.stem}.recording-{os.getpid() if pid is None else pid}{path.suffix}")


def check_output_file(path: str | Path, suffix: str, option: str) -> Path:
    """An output file path checked before any work: the suffix, an existing writable folder, not a folder itself
    (nor its incomplete twin). Raises InputError naming ``option``."""
    path = Path(path)
    if not str(path).strip() or path.suffix.lower() != suffix:
        raise InputError(f"{option}: file name must end in {suffix}, got {str(path)!r}")
    check_output_folder(path.parent, option)
    for candidate in (path, incomplete_path(path)):
        if candidate.is_dir():
            raise InputError(f"{option}: {str(candidate)!r} is a directory")
    return path


def check_output_folder(folder: str | Path, option: str) -> None:
    """InputError naming ``option`` unless ``folder`` is an existing folder this process can create files in
    (permissions, then a probe file: root passes the permission test even where nothing can be written)."""
    folder = Path(folder)
    if not folder.is_dir():
        problem = "is not a folder" if folder.exists() else "does not exist"
        raise InputError(f"{option}: folder {str(folder)!r} {problem}")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise InputError(f"{option}: folder {str(folder)!r} is not writable")
    try:
        handle, probe = tempfile.mkstemp(dir=folder, prefix=".vbi-probe-")
    except OSError as error:
        raise InputError(f"{option}: cannot write in folder {str(folder)!r} ({error.strerror})") from None
    os.close(handle)
    os.unlink(probe)

"""Output folders written atomically, locked, never outside their parent.

Every folder the package writes (a saved result, a ``reproduce`` folder, a
study's folder) goes through :func:`atomic_folder`:

- the content is written into a hidden temporary folder beside the target
  (``.<name>.tmp-<pid>-<random>``) and renamed to the target at the end, so
  that an interrupted or failed write leaves no folder that looks complete
  (a killed process leaves only its hidden temporary folder, removed by the
  next writer of the same target);
- an existing result is replaced only with ``force=True`` (the command
  line's ``--force``); a folder that is not empty and holds no result of
  this package is never replaced;
- a lock file beside the target (``.<name>.lock``) refuses a second writer
  while the first runs (a lock left by a dead process on this machine is
  taken over).

:func:`safe_name` turns a free-text name (a scenario's ``name``) into one
file-name component, so that nothing is written outside the chosen folder.
"""

import contextlib
import errno
import os
import re
import secrets
import shutil
import socket
from collections.abc import Iterator
from pathlib import Path

RESULT_MARKERS = (
    "result.json",
    "logs.npz",
    "metrics.json",
    "comparison.md",
    "sweep.csv",
    "compare.csv",
    "study.json",
)
"""Files that mark a folder as written by this package (a result, a
``reproduce`` folder, a study): such a folder may be replaced with
``force``; a non-empty folder without any of them never is."""


class OutputExistsError(FileExistsError):
    """The target folder holds a result and ``force`` was not given."""


class OutputLockedError(OSError):
    """Another process is writing the same target folder."""


def safe_name(name: str, fallback: str = "unnamed") -> str:
    """``name`` as one safe file-name component.

    Runs of characters other than letters, digits, ``.``, ``_`` and ``-`` are
    replaced with ``_`` and leading or trailing dots and underscores are
    dropped, so that ``../../escaped`` gives ``escaped`` and the result never
    names a parent folder, a hidden file or a path.

    Args:
        name: free text (e.g. a scenario's ``name``).
        fallback: the component when nothing is left.
    """
    if not isinstance(name, str):
        raise TypeError(f"name must be a string, got {name!r}")
    cleaned = re.sub(r"[^A-Za-z0-9._-]+", "_", name).strip("._")
    return cleaned[:120] or fallback


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _owner(path: Path) -> tuple[str, int] | None:
    """The (host, pid) written in a lock file, or None if unreadable."""
    try:
        host, pid = path.read_text().split()[:2]
        return host, int(pid)
    except (OSError, ValueError):
        return None


def _stale(host_pid: tuple[str, int] | None) -> bool:
    """Whether a lock's owner is a dead process of this machine."""
    if host_pid is None:
        return False
    host, pid = host_pid
    return host == socket.gethostname() and not _pid_alive(pid)


def is_result_folder(folder: Path) -> bool:
    """Whether ``folder`` holds a file of :data:`RESULT_MARKERS`."""
    return any((Path(folder) / m).exists() for m in RESULT_MARKERS)


def check_target(target, force: bool = False) -> Path:
    """Checks that ``target`` may be written; returns it as a Path.

    Args:
        target: the folder to write.
        force: allow replacing an existing result.

    Raises:
        OutputExistsError: ``target`` holds a result and ``force`` is False.
        OSError: ``target`` is a file, or a non-empty folder that holds no
            result of this package (never replaced), naming it.
    """
    folder = Path(target)
    if folder.exists() and not folder.is_dir():
        raise OSError(
            errno.ENOTDIR, f"output folder '{folder}' exists and is not a folder"
        )
    if folder.is_dir() and any(folder.iterdir()):
        if not is_result_folder(folder):
            raise OSError(
                errno.ENOTEMPTY,
                f"output folder '{folder}' is not empty and holds no lwr-safety "
                "result: it is never replaced; choose a new or empty folder",
            )
        if not force:
            raise OutputExistsError(
                errno.EEXIST,
                f"output folder '{folder}' holds a result already; give --force "
                "(Python: force=True) to replace it, or choose another folder",
            )
    return folder


@contextlib.contextmanager
def folder_lock(target) -> Iterator[Path]:
    """Holds the lock file ``.<name>.lock`` beside ``target``.

    Raises:
        OutputLockedError: another live process holds it.
    """
    folder = Path(target)
    folder.parent.mkdir(parents=True, exist_ok=True)
    lock = folder.parent / f".{folder.name}.lock"
    for _ in range(2):
        try:
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            owner = _owner(lock)
            if _stale(owner):
                lock.unlink(missing_ok=True)
                continue
            who = f" (process {owner[1]} on {owner[0]})" if owner else ""
            raise OutputLockedError(
                errno.EBUSY,
                f"output folder '{folder}' is being written by another run{who}; "
                f"wait for it, or remove '{lock}' if no run is going on",
            ) from None
        with os.fdopen(fd, "w") as f:
            f.write(f"{socket.gethostname()} {os.getpid()}\n")
        break
    else:  # pragma: no cover - a lock re-created between our two tries
        raise OutputLockedError(
            errno.EBUSY, f"output folder '{folder}' is being written by another run"
        )
    try:
        yield lock
    finally:
        lock.unlink(missing_ok=True)


def _remove_dead_temporaries(folder: Path) -> None:
    """Removes temporary folders of ``folder`` left by dead processes."""
    pattern = re.compile(rf"^\.{re.escape(folder.name)}\.(tmp|old)-(\d+)-[0-9a-f]+$")
    if not folder.parent.is_dir():
        return
    for entry in folder.parent.iterdir():
        match = pattern.match(entry.name)
        if match and entry.is_dir() and not _pid_alive(int(match.group(2))):
            shutil.rmtree(entry, ignore_errors=True)


@contextlib.contextmanager
def atomic_folder(target, force: bool = False) -> Iterator[Path]:
    """Writes a folder atomically: yields a temporary folder, then renames it.

    On a normal exit the temporary folder replaces ``target`` (an existing
    result is first moved aside, then removed; its hidden top-level files,
    such as a ``.gitignore``, are carried over); on an exception (an error,
    Ctrl-C) it is removed and ``target`` is left as it was.

    Args:
        target: the folder to write (its parents are created).
        force: allow replacing an existing result.

    Yields:
        The temporary folder to write into, beside ``target``.

    Raises:
        OutputExistsError, OSError: as :func:`check_target`.
        OutputLockedError: another process is writing ``target``.
    """
    shown = check_target(target, force)
    # The mechanics on the absolute path: "." or "out/.." have a usable name
    # and parent there; messages keep the path as given.
    folder = shown.absolute()
    try:
        folder.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OSError(
            e.errno, f"cannot write to output folder '{shown}': {e.strerror or e}"
        ) from None
    with folder_lock(folder):
        check_target(shown, force)  # again: another run may have just ended
        _remove_dead_temporaries(folder)
        tag = f"{os.getpid()}-{secrets.token_hex(4)}"
        tmp = folder.parent / f".{folder.name}.tmp-{tag}"
        tmp.mkdir()
        try:
            yield tmp
            old = None
            if folder.is_dir():
                # The old folder's own hidden files (a .gitignore, ...) that
                # the new output does not write are kept.
                for hidden in folder.glob(".*"):
                    if hidden.is_file() and not (tmp / hidden.name).exists():
                        shutil.copy2(hidden, tmp / hidden.name)
                # An existing result (checked above): moved aside, then gone.
                old = folder.parent / f".{folder.name}.old-{tag}"
                folder.rename(old)
            tmp.rename(folder)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)


@contextlib.contextmanager
def atomic_file(path) -> Iterator[Path]:
    """Yields a temporary file beside ``path``, renamed to ``path`` at the end.

    A reader of ``path`` sees the old file or the new one, never a part; on
    an exception the temporary file is removed and ``path`` left as it was.
    """
    path = Path(path)
    tmp = path.parent / f".{path.name}.tmp-{os.getpid()}-{secrets.token_hex(4)}"
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def atomic_write_text(path, text: str) -> Path:
    """Writes a text file through a temporary file renamed at the end."""
    with atomic_file(path) as tmp:
        tmp.write_text(text)
    return Path(path)


FIGURE_DPI = 110
"""The resolution of the PNG figures the package writes (dots per inch)."""


def write_figure(figure, path, dpi: float = FIGURE_DPI) -> Path:
    """Writes a matplotlib figure as PNG through a temporary file renamed at the end."""
    with atomic_file(path) as tmp:
        figure.savefig(tmp, dpi=dpi, format="png")
    return Path(path)


def check_writable_target(target, force: bool = False) -> Path:
    """Checks, before any work, that ``target`` can be written as a folder.

    Creates the missing parents and probes that a file can be written
    beside ``target``; ``target`` itself is not created (an interrupted run
    leaves nothing there).

    Raises:
        OutputExistsError, OSError: as :func:`check_target`, or the parent
            cannot be written, naming ``target``.
    """
    folder = check_target(target, force)
    probe_writable(folder.absolute().parent, folder)
    return folder


def ensure_writable_dir(path) -> Path:
    """Creates the folder ``path`` if needed and checks that it is writable.

    Raises:
        OSError: the folder cannot be created or written (e.g. it is a file,
            or permission is denied), with a message naming it.
    """
    folder = Path(path)
    if folder.exists() and not folder.is_dir():
        raise OSError(
            errno.ENOTDIR, f"output folder '{folder}' exists and is not a folder"
        )
    probe_writable(folder, folder)
    return folder


def probe_writable(folder: Path, shown) -> None:
    """Creates ``folder`` if needed and writes (then removes) a file in it.

    Raises:
        OSError: it cannot be created or written, naming ``shown`` (the
            output folder the user asked for).
    """
    try:
        folder.mkdir(parents=True, exist_ok=True)
        probe = folder / f".lwr_safety.probe-{os.getpid()}"
        probe.write_text("")
        probe.unlink()
    except OSError as e:
        reason = e.strerror or str(e)
        raise OSError(
            e.errno, f"cannot write to output folder '{shown}': {reason}"
        ) from None

"""Putting output files on disk without harm: atomic replacement (write, fsync, rename), the
check of an ``--out`` path before any work, and the exclusive lock of a result path."""

from __future__ import annotations

import contextlib
import errno
import os
import secrets
import socket
import stat
from pathlib import Path
from typing import Iterator, Sequence

import h5py

from ..config.limits import PATH_ECHO_MAX
from ..config.sections import clipped as _clipped


# ------------------------------------------------------------------ atomic files

@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` only if the block succeeds.

    The temporary name is ``<path>.tmp<pid>.<random hex>`` (same directory, hence same file
    system, so the rename is atomic; unique even for two processes of one pid on two hosts). The
    temporary file is flushed to disk (``fsync``) before the rename, so after a crash or on a
    full disk ``path`` holds either the old or the new content. On an exception the temporary
    file is removed and ``path`` is untouched.
    """
    path = Path(path)
    tmp = path.with_name(f"{path.name}.tmp{os.getpid()}.{secrets.token_hex(4)}")
    try:
        yield tmp
        _fsync(tmp)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


@contextlib.contextmanager
def atomic_hdf5(path: str | os.PathLike) -> Iterator[h5py.File]:
    """Yield a new HDF5 file held in memory; once the block succeeds, its bytes go to ``path``
    through :func:`atomic_path` (so ``path`` holds the old content or the new, never a part).

    HDF5 buffers its writes and meets a full disk only when it flushes, which h5py reports from
    finalisers: on a full tmpfs (2026-12-23) a run printed hundreds of ignored exceptions, a
    multi-line error and died of a segmentation fault at exit. Built in memory (HDF5's core
    driver, no backing store), the file reaches the disk by plain writes, whose OSError is one
    clean exception, and the temporary is removed. The memory is the file's size, which the run
    holds anyway (the results it writes, a checkpoint's state).
    """
    # named like atomic_path's temporary (nothing is created under that name: no backing store)
    name = f"{Path(path).name}.tmp{os.getpid()}.{secrets.token_hex(4)}"
    f = h5py.File(name, "w", driver="core", backing_store=False)
    try:
        yield f
        f.flush()
        image = f.id.get_file_image()
    finally:
        f.close()
    with atomic_path(path) as tmp, open(tmp, "wb") as out:
        out.write(image)


def _fsync(path: Path):
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


class OutputPathError(ValueError):
    """The result path cannot be written (a directory, under a file, a read-only place)."""


class OutputBusy(RuntimeError):
    """Another run holds the lock of this result path."""


#: the first bytes of an HDF5 file without a user block (every file warpgran writes)
HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"


def is_warpgran_result(path: str | os.PathLike) -> bool:
    """Whether ``path`` is a regular file holding a warpgran result: HDF5 whose
    ``/h5md/creator`` attribute ``name`` is ``warpgran`` (docs/output.md). Reads 8 bytes of
    anything else, and never opens a device, FIFO or socket."""
    path = Path(path)
    try:
        if not stat.S_ISREG(os.stat(path).st_mode):
            return False
        with open(path, "rb") as f:
            if f.read(len(HDF5_SIGNATURE)) != HDF5_SIGNATURE:
                return False
        with h5py.File(path, "r", locking=False) as f:
            name = f["h5md/creator"].attrs.get("name") if "h5md/creator" in f else None
    except Exception:  # noqa: BLE001 - unreadable or damaged: not a result we may replace
        return False
    return (name.decode() if isinstance(name, bytes) else name) == "warpgran"


def clipped(path) -> str:
    """A file name as an error line shows it: whole up to Linux's PATH_MAX, line breaks escaped."""
    return _clipped(path, PATH_ECHO_MAX)


def refuse_special_file(path: str | os.PathLike, head: str, expected: str = "a file name") -> None:
    """Refuse an existing ``path`` that is not a regular file (a directory, device, FIFO, socket
    or a dangling link): replacing or opening it would not be writing a file of ours. ``head``
    starts the one-line error (``--out: the result file X``, ``--json X:``)."""
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        raise OutputPathError(f"{head} is a link to nothing; refusing to replace it") from None
    except (OSError, ValueError) as e:
        raise OutputPathError(f"{head} cannot be used ({getattr(e, 'strerror', None) or e})") from None
    if stat.S_ISDIR(mode):
        raise OutputPathError(f"{head} is a directory, expected {expected}")
    if not stat.S_ISREG(mode):
        raise OutputPathError(f"{head} is not a regular file (a device, FIFO or socket); refusing to write to it")


def is_warpgran_png(path: str | os.PathLike) -> bool:
    """Whether ``path`` is a regular PNG file whose ``Software`` text chunk is ``warpgran`` or
    starts with ``warpgran `` (the figures the commands draw tag themselves ``warpgran
    <version>``); reads the chunks before the image data only."""
    sw = png_software(path) or ""
    return sw == "warpgran" or sw.startswith("warpgran ")


def png_software(path: str | os.PathLike) -> str | None:
    """The ``Software`` text chunk of a regular PNG file (``warpgran 0.x``, ``Matplotlib
    version...``), or None (no PNG, no such chunk); reads the chunks before the image data only."""
    try:
        if not stat.S_ISREG(os.stat(path).st_mode):
            return None
        with open(path, "rb") as f:
            if f.read(8) != b"\x89PNG\r\n\x1a\n":
                return None
            while True:
                head = f.read(8)
                if len(head) < 8:
                    return None
                size, kind = int.from_bytes(head[:4], "big"), head[4:]
                if kind in (b"IDAT", b"IEND") or size > 1 << 20:
                    return None
                data = f.read(size + 4)[:size]  # the chunk and its CRC
                if kind == b"tEXt" and data.startswith(b"Software\0"):
                    return data[len(b"Software\0"):].decode("latin-1")
    except OSError:
        return None


def check_output_path(path: str | os.PathLike, protect: Sequence[str | os.PathLike] = ()) -> Path:
    """Raise :class:`OutputPathError` (one line) unless a result can be written at ``path``
    without destroying anything that is not warpgran's.

    ``path`` must be a file name (not empty, not a directory), not one of ``protect`` (the input
    files), and, where it exists, a warpgran result (:func:`is_warpgran_result`), which the run
    will replace; anything else there (another file, a device, a FIFO, a socket, a dangling
    link) is refused. The run's lock ``<path>.lock`` must be warpgran's too where it exists
    (empty, or the ``pid ...`` line of :class:`OutputLock`); its run directory ``<path>.run/``
    is checked by :meth:`warpgran.ensemble.checkpoint.RunDirectory.check_place`. The nearest
    existing ancestor must be a directory in which this process can create a file (checked by
    creating and removing a probe, since ``os.access`` says yes to root on a read-only file
    system). Creates nothing that stays.
    """
    path = Path(path)
    if str(path).strip() == "" or path.name in ("", ".", ".."):
        raise OutputPathError(f"--out {str(path)!r}: expected a file name")
    if path.is_dir():
        raise OutputPathError(f"--out {path}: is a directory, expected a file name")
    for p in protect:
        try:
            if path.exists() and os.path.samefile(path, p):
                raise OutputPathError(f"--out {path}: is the input file {p}; refusing to overwrite it")
        except OSError:
            pass
    if path.exists() or path.is_symlink():
        refuse_special_file(path, f"--out: the result file {clipped(path)}")
        if not is_warpgran_result(path):
            raise OutputPathError(f"--out {path}: exists and is not a warpgran result file; refusing to overwrite "
                                  f"it (move it away or choose another --out)")
    lock = path.with_name(path.name + ".lock")
    if lock.exists() or lock.is_symlink():
        refuse_special_file(lock, f"--out: the lock file {clipped(lock)}")
        try:
            with open(lock, "rb") as f:
                head = f.read(OutputLock.MAX_BYTES + 1)
        except OSError as e:
            raise OutputPathError(f"--out {path}: the lock file {lock} cannot be read ({e.strerror or e})") from None
        if lock.is_symlink() or len(head) > OutputLock.MAX_BYTES or (head and not head.startswith(b"pid ")):
            raise OutputPathError(f"--out {path}: {lock} exists and is not a warpgran lock file; refusing to "
                                  f"overwrite it")
    check_parent(path)
    return path


def check_parent(path: str | os.PathLike, option: str = "--out") -> Path:
    """Raise :class:`OutputPathError` (one line naming ``option``) unless the nearest existing
    ancestor of ``path`` is a directory in which this process can create a file (checked by
    creating and removing a probe, since ``os.access`` says yes to root on a read-only file
    system). Returns that ancestor; creates nothing that stays."""
    path = Path(path)
    anc = path.parent
    while not anc.exists():
        if anc.is_symlink() or anc == anc.parent:
            break
        anc = anc.parent
    if not anc.is_dir():
        raise OutputPathError(f"{option} {clipped(path)}: {clipped(anc)} is not a directory")
    probe = anc / f".{path.name}.probe{os.getpid()}.{secrets.token_hex(4)}"
    try:
        fd = os.open(probe, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o600)
    except OSError as e:
        raise OutputPathError(f"{option} {clipped(path)}: cannot create files in {clipped(anc)} ({e.strerror or e})") from None
    os.close(fd)
    os.unlink(probe)
    return anc


class OutputLock:
    """An exclusive lock ``<result>.lock`` held by the one run that writes this result.

    ``acquire`` takes a non-blocking ``flock`` on the lock file and checks that the locked file
    is still the one at the path (a run that released it meanwhile unlinks it), so two
    processes can never both hold it; a second run gets :class:`OutputBusy` naming the holder.
    ``release`` unlinks the file, then unlocks. A killed process releases the lock with its
    file descriptor (the kernel does it), leaving a stale file that the next run locks and
    reuses. ``flock`` is local to a host on some network file systems: do not aim runs on two
    hosts at one result path.
    """

    #: longest content of a lock file (one ``pid <pid> on <host>`` line); a longer file is not one
    MAX_BYTES = 512

    def __init__(self, result_path: str | os.PathLike):
        result_path = Path(result_path)
        self.path = result_path.with_name(result_path.name + ".lock")
        self.fd: int | None = None

    def acquire(self) -> "OutputLock":
        import fcntl

        self.path.parent.mkdir(parents=True, exist_ok=True)
        while True:
            fd = os.open(self.path, os.O_CREAT | os.O_RDWR, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as e:
                holder = ""
                with contextlib.suppress(OSError):
                    holder = os.pread(fd, 200, 0).decode(errors="replace").strip()
                os.close(fd)
                if e.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                    raise OutputBusy(f"another run is writing this result (lock {self.path} held"
                                     f"{' by ' + holder if holder else ''}): wait for it, or pass another --out") from None
                raise
            try:
                same = os.fstat(fd).st_ino == os.stat(self.path).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)  # the holder released (unlinked) it between our open and flock: retry
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"pid {os.getpid()} on {socket.gethostname()}\n".encode(), 0)
        self.fd = fd
        return self

    def release(self):
        if self.fd is None:
            return
        with contextlib.suppress(FileNotFoundError):
            os.unlink(self.path)
        os.close(self.fd)
        self.fd = None

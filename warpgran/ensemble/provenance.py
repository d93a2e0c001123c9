"""Provenance of a result: the versions of the software that wrote it, the git revision of the
checkout it ran from, the CUDA driver and toolkit, and the command line as typed."""

from __future__ import annotations

import os
import platform
import sys
from pathlib import Path
from typing import Sequence

import h5py
import numpy as np


def source_revision(package_dir: str | os.PathLike | None = None) -> tuple[str, str]:
    """(git commit, dirty flag) of the checkout warpgran runs from.

    The commit is the 40-digit hash of ``HEAD``; the flag is ``"true"`` when tracked files differ
    from it (``git status --porcelain --untracked-files=no``), else ``"false"``. Both are
    ``"none (not a git checkout)"`` for an installed copy: the package directory must lie in a
    work tree whose top holds ``pyproject.toml`` and ``warpgran/`` (so that an unrelated
    repository around a ``site-packages`` is not taken for warpgran's), and ``"unknown"`` when
    git is not installed.
    """
    import subprocess

    pkg = Path(package_dir) if package_dir is not None else Path(__file__).resolve().parents[1]
    none = ("none (not a git checkout)",) * 2

    def git(*args):
        return subprocess.run(["git", "-C", str(pkg), *args], capture_output=True, text=True, timeout=10)

    try:
        top = git("rev-parse", "--show-toplevel")
        if top.returncode != 0:
            return none
        root = Path(top.stdout.strip())
        if not ((root / "pyproject.toml").is_file() and (root / "warpgran").resolve() == pkg.resolve()):
            return none
        head = git("rev-parse", "HEAD")
        if head.returncode != 0:
            return none
        status = git("status", "--porcelain", "--untracked-files=no")
        dirty = "unknown" if status.returncode != 0 else ("true" if status.stdout.strip() else "false")
        return head.stdout.strip(), dirty
    except (OSError, subprocess.SubprocessError):
        return ("unknown", "unknown")


def driver_version_from_libcuda(load=None) -> tuple[int, int] | None:
    """The installed CUDA driver's version (major, minor) from ``cuDriverGetVersion`` of
    ``libcuda.so.1`` itself (it needs no ``cuInit``), or None without a driver. ``load`` opens a
    library by name (``ctypes.CDLL``; a test passes a fake)."""
    import ctypes

    load = load or ctypes.CDLL
    for name in ("libcuda.so.1", "libcuda.so", "nvcuda.dll"):
        try:
            lib = load(name)
        except OSError:
            continue
        v = ctypes.c_int(0)
        if lib.cuDriverGetVersion(ctypes.byref(v)) == 0 and v.value > 0:  # CUDA_SUCCESS; 12080 = 12.8
            return v.value // 1000, (v.value % 1000) // 10
    return None


def cuda_versions(load=None) -> dict[str, str]:
    """CUDA driver and toolkit versions ("12.8"), or why there is none.

    The toolkit is the one Warp was built with (``wp.get_cuda_toolkit_version``); the driver is
    the installed one: Warp's ``wp.get_cuda_driver_version``, which is None where Warp found the
    driver uninitialised at its start, then the driver's own answer
    (:func:`driver_version_from_libcuda`; ``load`` as there), so that a run on a GPU never records
    "none". "none (no CUDA driver)" only where neither finds a driver.
    """
    import warp as wp

    def text(get, what):
        try:
            v = get()
        except Exception as e:  # noqa: BLE001 - an old Warp without the call, or no driver at all
            return f"unknown ({e.__class__.__name__})"
        if v is None:
            return f"none (no CUDA {what})"
        return ".".join(str(x) for x in v) if isinstance(v, (tuple, list)) else str(v)

    def driver():
        return wp.get_cuda_driver_version() or driver_version_from_libcuda(load)

    wp.init()
    return {"cuda_driver": text(driver, "driver"),
            "cuda_toolkit": text(wp.get_cuda_toolkit_version, "toolkit")}


def versions() -> dict[str, str]:
    """Versions and provenance of the software that wrote a result: warpgran (with its git
    commit as a local version label, ``0.1.0+g<12 hex>`` and ``.dirty``, when run from a checkout),
    ``git_commit``, ``git_dirty`` (:func:`source_revision`), warp, ``cuda_driver``,
    ``cuda_toolkit`` (:func:`cuda_versions`), numpy, h5py, HDF5 and Python (the ensemble adds
    mpi4py and MPI)."""
    import warp

    from .. import __version__

    commit, dirty = source_revision()
    version = __version__
    if len(commit) == 40:
        version += f"+g{commit[:12]}" + (".dirty" if dirty == "true" else "")
    return {"warpgran": version, "git_commit": commit, "git_dirty": dirty, "warp": warp.config.version,
            **cuda_versions(), "numpy": np.__version__, "h5py": h5py.__version__,
            "hdf5": h5py.version.hdf5_version, "python": platform.python_version()}


def command_line(argv: Sequence[str] | None = None, orig_argv: Sequence[str] | None = None) -> str:
    """The command as the user typed it, as one shell-quoted line.

    ``python -m warpgran.ensemble configs/x.toml --set run.cycles=4`` and ``warpgran run
    configs/x.toml``, not the path of the script Python ran: the interpreter and a console
    script are named by their file name (``python3.11``, ``warpgran``), the rest is verbatim. A
    launcher in front (``mpirun -n 4``) is not visible to Python and not recorded (``/run``'s
    ``ranks`` says how many ranks ran). ``argv`` and ``orig_argv`` default to ``sys.argv`` and
    ``sys.orig_argv``.
    """
    import shlex

    argv = list(sys.argv if argv is None else argv)
    orig = list(getattr(sys, "orig_argv", []) if orig_argv is None else orig_argv)
    if len(orig) >= 3 and orig[1] == "-m":  # python -m warpgran[.ensemble] ...
        return shlex.join([Path(orig[0]).name] + orig[1:])
    if argv and argv[0].endswith(".py") and len(orig) >= 2:  # python path/to/script.py ...
        return shlex.join([Path(orig[0]).name] + orig[1:])
    return shlex.join([Path(argv[0]).name if argv else "warpgran"] + argv[1:])

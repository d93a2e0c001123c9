"""The files of every command, checked before any work: one pre-flight for what a command reads
and one policy for where it writes (``warpgran plot | snapshot | info | bench | pareto |
stability``; ``warpgran run`` keeps its own, :func:`~warpgran.ensemble.output_files.check_output_path`).

Inputs (:func:`check_result`, :func:`check_config`, :func:`check_trajectory`, :func:`check_source`):
the path exists, is a regular file this process can read, is not empty, and is the kind expected
by its content, not its name: a warpgran result (HDF5 with ``/h5md/creator`` ``warpgran``, not a
checkpoint of a run directory, not truncated), a config (UTF-8 text, not HDF5 or GSD), a GSD
trajectory with at least one frame. Indices and counts are checked against what the file holds
(:func:`check_index`, :func:`check_count`). A refusal is :class:`InputFileError`, one line that
names the file or option and what was expected; the commands print it and exit with code 2.

Outputs (:func:`check_output`, :func:`check_output_dir`): a file name, never one of the command's
inputs, never a directory, device, FIFO, socket or dangling link, and where a file exists it must
be one the same command wrote (a PNG or GIF whose metadata names warpgran, a JSON record of the
same tool, a PDF whose creator is warpgran, the Table I CSV); anything else is refused, never
replaced. The nearest existing folder must accept a new file. Writes go through
:func:`~warpgran.ensemble.output_files.atomic_path` (a temporary file beside the target, then
``os.replace``), so an error leaves the old file or nothing, never half a file.
"""

from __future__ import annotations

import json
import os
import stat
from pathlib import Path
from collections.abc import Callable, Iterable, Sequence

from .output_files import (HDF5_SIGNATURE, OutputPathError, atomic_path, check_parent, clipped, is_warpgran_png,
                           png_software, refuse_special_file)

#: the first 8 bytes of a GSD file (gsd/gsd.c: GSD_MAGIC_ID 0x65DF65DF65DF65DF, little endian)
GSD_SIGNATURE = (0x65DF65DF65DF65DF).to_bytes(8, "little")
#: largest config file read [bytes]: the largest of configs/ is below 8 KiB, and a config is read
#: whole into memory, so a larger "config" is some other file given by mistake
MAX_CONFIG_BYTES = 1 << 20
#: largest JSON file read to tell whether it is a tool's own record [bytes]: a bench, pareto or
#: stability record of the default grids is below 1 MiB
MAX_JSON_BYTES = 64 << 20
#: bytes at the end of a PDF searched for its creator: matplotlib writes the /Info dictionary
#: after the last page, followed only by the cross-reference table (20 bytes an object)
PDF_TAIL_BYTES = 1 << 20
#: the creator string warpgran writes into its PNG, GIF and PDF files
CREATOR = "warpgran"
#: the first line of Table I's CSV (warpgran.tools.plot.write_teff_table)
TEFF_HEADER = "A0,phi,alpha,kT_eff,kT_eff_err,U0,U0_err,chi2,dof"


class InputFileError(ValueError):
    """A command's input file or index cannot be used (missing, unreadable, of another kind,
    damaged, out of range): one line naming the file or option."""


# ------------------------------------------------------------------ inputs


def _named(path: str | os.PathLike, option: str) -> str:
    """How a refusal names an input: its option, then the path (clipped)."""
    return f"{option + ' ' if option else ''}{clipped(path)}"


def _regular_file(path: str | os.PathLike, what: str, option: str) -> bytes:
    """The first 8 bytes of ``path`` after checking it is a readable, non-empty regular file."""
    p = Path(path)
    name = _named(p, option)
    try:
        st = os.stat(p)
    except FileNotFoundError:
        link = p.is_symlink()
        raise InputFileError(f"{name}: {'is a link to nothing' if link else 'no such file'}, "
                             f"expected {what}") from None
    except (OSError, ValueError) as e:
        raise InputFileError(f"{name}: cannot be read ({getattr(e, 'strerror', None) or e}), expected {what}") from None
    if stat.S_ISDIR(st.st_mode):
        raise InputFileError(f"{name}: is a directory, expected {what}")
    if not stat.S_ISREG(st.st_mode):
        raise InputFileError(f"{name}: is not a regular file (a device, FIFO or socket), expected {what}")
    try:
        with open(p, "rb") as f:
            head = f.read(len(HDF5_SIGNATURE))
    except OSError as e:
        raise InputFileError(f"{name}: cannot be read ({e.strerror or e}), expected {what}") from None
    if not head:
        raise InputFileError(f"{name}: is empty, expected {what}")
    return head


def _kind_of(head: bytes) -> str:
    if head == HDF5_SIGNATURE:
        return "an HDF5 file"
    if head == GSD_SIGNATURE:
        return "a GSD trajectory"
    try:
        head.decode("utf-8")
    except UnicodeDecodeError:
        return "a binary file of another kind"
    return "a text file"


def check_result(path: str | os.PathLike, option: str = "") -> int:
    """Raise :class:`InputFileError` unless ``path`` is a readable warpgran result file; returns
    its number of sweep points. A checkpoint (a file of ``<result>.run/``), a foreign HDF5 file,
    a truncated one and any non-HDF5 file are refused by their content."""
    import h5py

    what = "a warpgran result file (HDF5 of warpgran run)"
    head = _regular_file(path, what, option)
    name = _named(path, option)
    if head != HDF5_SIGNATURE:
        raise InputFileError(f"{name}: is {_kind_of(head)}, expected {what}")
    try:
        with h5py.File(path, "r", locking=False) as f:
            creator = f["h5md/creator"].attrs.get("name") if "h5md/creator" in f else None
            creator = creator.decode() if isinstance(creator, bytes) else creator
            checkpoint = "arrays" in f and "sha256" in f.attrs
            if creator == "warpgran":
                n = int(f["parameters"].attrs["n_points"])
                if n < 1 or "parameters/points/point_0000/config" not in f:
                    raise KeyError("parameters/points")
    except InputFileError:
        raise
    except KeyError:
        raise InputFileError(f"{name}: is a warpgran result without its parameters (damaged or written by an "
                             f"older version), expected {what}") from None
    except Exception:  # noqa: BLE001 - h5py raises OSError or RuntimeError on a truncated or damaged file
        raise InputFileError(f"{name}: is damaged or truncated (HDF5 cannot open it), expected {what}") from None
    if creator != "warpgran":
        if checkpoint:
            raise InputFileError(f"{name}: is a checkpoint of a run directory, not a result; expected {what}")
        raise InputFileError(f"{name}: is an HDF5 file of another program (no /h5md/creator 'warpgran'), "
                             f"expected {what}")
    return n


def check_config(path: str | os.PathLike, option: str = "") -> Path:
    """Raise :class:`InputFileError` unless ``path`` is a readable, non-empty UTF-8 text file of at
    most :data:`MAX_CONFIG_BYTES` (its TOML is checked by :func:`warpgran.config.load_config`)."""
    what = "a config (TOML text)"
    head = _regular_file(path, what, option)
    name = _named(path, option)
    if head in (HDF5_SIGNATURE, GSD_SIGNATURE):
        raise InputFileError(f"{name}: is {_kind_of(head)}, expected {what}")
    size = os.stat(path).st_size
    if size > MAX_CONFIG_BYTES:
        raise InputFileError(f"{name}: is {size} bytes, expected {what} of at most {MAX_CONFIG_BYTES} bytes")
    try:
        Path(path).read_bytes().decode("utf-8")
    except UnicodeDecodeError:
        raise InputFileError(f"{name}: is not UTF-8 text, expected {what}") from None
    return Path(path)


def check_trajectory(path: str | os.PathLike, option: str = "") -> int:
    """Raise :class:`InputFileError` unless ``path`` is a readable GSD trajectory with at least one
    frame (the ``gsd`` package is needed to read it); returns its number of frames."""
    what = "a GSD trajectory of [trajectory]"
    head = _regular_file(path, what, option)
    name = _named(path, option)
    if head != GSD_SIGNATURE:
        raise InputFileError(f"{name}: is {_kind_of(head)}, expected {what}")
    try:
        import gsd.hoomd
    except ImportError:
        raise InputFileError(f"{name}: reading a GSD trajectory needs the gsd package (pip install gsd)") from None
    try:
        with gsd.hoomd.open(path, mode="r") as f:
            n = len(f)
    except Exception:  # noqa: BLE001 - gsd raises RuntimeError or OSError on a damaged file
        raise InputFileError(f"{name}: is damaged or truncated (gsd cannot open it), expected {what}") from None
    if n < 1:
        raise InputFileError(f"{name}: holds no frame, expected {what} with at least one")
    return n


def check_source(path: str | os.PathLike, option: str = "",
                 allowed: Sequence[str] = ("result", "trajectory", "config")) -> str:
    """The kind of a command's source, ``"result"``, ``"trajectory"`` or ``"config"`` (one of
    ``allowed``), after its check: a name ending in ``.h5``/``.hdf5`` must be a result, ``.gsd`` a
    trajectory, ``.toml`` a config; any other name is taken for what its first bytes say."""
    suffix = Path(path).suffix.lower()
    if suffix in (".h5", ".hdf5"):
        kind = "result"
    elif suffix == ".gsd":
        kind = "trajectory"
    elif suffix == ".toml":
        kind = "config"
    else:
        head = _regular_file(path, "a result, config or GSD trajectory", option)
        kind = {HDF5_SIGNATURE: "result", GSD_SIGNATURE: "trajectory"}.get(head, "config")
    if kind not in allowed:
        names = {"result": "a result file", "trajectory": "a GSD trajectory", "config": "a config (TOML)"}
        raise InputFileError(f"{_named(path, option)}: is {names[kind]}, expected "
                             f"{' or '.join(names[k] for k in allowed)}")
    {"result": check_result, "trajectory": check_trajectory, "config": check_config}[kind](path, option)
    return kind


def check_index(option: str, value: int, count: int, what: str, negative: bool = False) -> int:
    """Raise :class:`InputFileError` unless ``0 <= value < count`` (with ``negative``, also
    ``-count <= value``: counted from the end); ``what`` says what holds ``count`` of them."""
    lo = -count if negative else 0
    if not lo <= value < count:
        allowed = f"{lo} to {count - 1}" if count else "none"
        raise InputFileError(f"{option} {value}: {what} has {count}, expected {allowed}")
    return value


def check_count(option: str, value: float, lo: float, hi: float, why: str = "") -> float:
    """Raise :class:`InputFileError` unless ``lo <= value <= hi``; ``why`` gives the bound's reason."""
    if not lo <= value <= hi:
        raise InputFileError(f"{option} {value}: expected {lo} to {hi}{' (' + why + ')' if why else ''}")
    return value


# ------------------------------------------------------------------ outputs


def _text_head(path: Path, limit: int) -> str | None:
    try:
        if os.stat(path).st_size > limit:
            return None
        return path.read_bytes().decode("utf-8")
    except (OSError, UnicodeDecodeError):
        return None


def is_warpgran_json(path: str | os.PathLike, tool: str) -> bool:
    """Whether ``path`` is a JSON record of ``warpgran <tool>`` (bench, pareto, stability): its
    ``creator`` is ``warpgran <tool>``, or (records written before there was one) its ``argv``
    starts with the tool's module or script (``warpgran.tools.<tool>``, ``warpgran.<tool>``,
    ``warpgran/<tool>.py``) or its ``command`` with ``python -m warpgran.<tool>``."""
    text = _text_head(Path(path), MAX_JSON_BYTES)
    try:
        data = json.loads(text) if text else None
    except (ValueError, RecursionError):
        return False
    if not isinstance(data, dict):
        return False
    argv = data.get("argv")
    names = {f"warpgran.{tool}", f"warpgran.tools.{tool}", f"warpgran/{tool}.py", f"warpgran/tools/{tool}.py"}
    # whole names only: "my_warpgran.bench" or "warpgran.stability_notes" are not the tool's
    named = (isinstance(argv, list)
             and any(str(x) == n or str(x).endswith("/" + n) for x in argv[:3] for n in names))
    command = str(data.get("command", ""))
    return (data.get("creator") == f"{CREATOR} {tool}" or named
            or any(command == c or command.startswith(c + " ")
                   for c in (f"python -m warpgran.{tool}", f"python -m warpgran.tools.{tool}")))


def is_warpgran_gif(path: str | os.PathLike) -> bool:
    """Whether ``path`` is a GIF whose comment names warpgran (:func:`warpgran.tools.snapshot.save_movie`);
    reads the header and the extension blocks before the first image."""
    try:
        with open(path, "rb") as f:
            head = f.read(13)
            if head[:6] not in (b"GIF87a", b"GIF89a"):
                return False
            if head[10] & 0x80:  # a global colour table of 3 * 2^(n+1) bytes
                f.seek(3 * 2 ** ((head[10] & 7) + 1), 1)
            while (block := f.read(2)) and block[0] == 0x21:  # extensions come before the image
                data = b""
                while (size := f.read(1)) and size[0]:
                    data += f.read(size[0])
                if block[1] == 0xFE and (data == CREATOR.encode() or data.startswith(CREATOR.encode() + b" ")):
                    return True
    except (OSError, IndexError):
        return False
    return False


def is_warpgran_pdf(path: str | os.PathLike) -> bool:
    """Whether ``path`` is a PDF whose ``/Creator`` is warpgran (the figures of warpgran plot)."""
    try:
        with open(path, "rb") as f:
            if f.read(5) != b"%PDF-":
                return False
            size = os.fstat(f.fileno()).st_size
            f.seek(max(0, size - PDF_TAIL_BYTES))
            return f"/Creator ({CREATOR}".encode() in f.read()
    except OSError:
        return False


def is_teff_table(path: str | os.PathLike) -> bool:
    """Whether ``path`` is Table I's CSV as warpgran plot writes it (its header line)."""
    text = _text_head(Path(path), MAX_CONFIG_BYTES)
    return bool(text) and text.split("\n", 1)[0] == TEFF_HEADER


#: output kind -> (file name ending, what it is, the test that a file there is the command's own)
OUTPUT_KINDS: dict[str, tuple[str, str, Callable[[Path], bool]]] = {
    "png": (".png", "a PNG figure of warpgran", is_warpgran_png),
    "gif": (".gif", "a GIF movie of warpgran", is_warpgran_gif),
    "pdf": (".pdf", "a PDF figure of warpgran", is_warpgran_pdf),
    "csv": (".csv", "Table I of warpgran plot", is_teff_table),
    "bench": (".json", "a JSON record of warpgran bench", lambda p: is_warpgran_json(p, "bench")),
    "pareto": (".json", "a JSON record of warpgran pareto", lambda p: is_warpgran_json(p, "pareto")),
    "stability": (".json", "a JSON record of warpgran stability", lambda p: is_warpgran_json(p, "stability")),
}


def _same_file(a: Path, b: str | os.PathLike) -> bool:
    try:
        return os.path.samefile(a, b)
    except (OSError, ValueError):
        return False


def _figure_of_record(p: Path, record: tuple[str | os.PathLike, str] | None) -> bool:
    """Whether ``p`` is a matplotlib PNG beside ``record`` = (its JSON path, tool), with the
    record's stem, the record being that tool's: a figure the tool drew before figures were
    tagged (``docs/stability.png`` beside ``docs/stability.json``)."""
    if record is None:
        return False
    json_path = Path(record[0])
    return (p.parent == json_path.parent and p.stem == json_path.stem
            and (png_software(p) or "").startswith("Matplotlib") and is_warpgran_json(json_path, record[1]))


def check_output(path: str | os.PathLike, kind: str, protect: Iterable[str | os.PathLike] = (),
                 option: str = "--out", record: tuple[str | os.PathLike, str] | None = None) -> Path:
    """Raise :class:`OutputPathError` (one line naming ``option``) unless a file of ``kind`` (a
    key of :data:`OUTPUT_KINDS`) can be written at ``path`` without destroying anything.

    ``path`` must be a file name ending as ``kind``'s files do, not one of ``protect`` (the
    command's inputs), and where something exists there it must be a regular file the same
    command wrote, which is replaced; a directory, device, FIFO, socket, dangling link or any
    other file is refused. A figure whose tool also writes a JSON ``record`` = (path, tool) is
    its own too when it is an untagged matplotlib PNG of the record's name beside that record
    (:func:`_figure_of_record`). Its nearest existing folder must accept a new file. Creates nothing."""
    suffix, what, own = OUTPUT_KINDS[kind]
    text = str(path)
    p = Path(path)
    if text.strip() == "" or p.name in ("", ".", ".."):
        raise OutputPathError(f"{option} {text!r}: expected a file name ending in {suffix}")
    if p.exists() or p.is_symlink():
        refuse_special_file(p, f"{option} {clipped(p)}:", f"a file name ending in {suffix}")
        for q in protect:
            if _same_file(p, q):
                raise OutputPathError(f"{option} {clipped(p)}: is the input file {clipped(q)}; refusing to replace it")
    if p.suffix.lower() != suffix:  # before the "own" test: the wrong ending is the reason to say
        raise OutputPathError(f"{option} {clipped(p)}: expected a file name ending in {suffix}")
    if (p.exists() or p.is_symlink()) and not own(p) and not _figure_of_record(p, record):
        raise OutputPathError(f"{option} {clipped(p)}: exists and is not {what}; refusing to replace it "
                              f"(move it away or choose another {option})")
    check_parent(p, option)
    return p


def check_output_dir(path: str | os.PathLike, protect: Sequence[str | os.PathLike] = (),
                     option: str = "--out") -> Path:
    """Raise :class:`OutputPathError` unless ``path`` is an existing directory or can be created
    as one (an existing file, device or dangling link there is refused). Returns the path."""
    if str(path).strip() == "":
        raise OutputPathError(f"{option} {str(path)!r}: expected a directory name")
    p = Path(path)
    if p.exists() or p.is_symlink():
        try:
            mode = os.stat(p).st_mode
        except (OSError, ValueError):
            raise OutputPathError(f"{option} {clipped(p)}: is a link to nothing; expected a directory") from None
        if not stat.S_ISDIR(mode):
            raise OutputPathError(f"{option} {clipped(p)}: exists and is not a directory; refusing to write into it")
        check_parent(p / "figure", option)
    else:
        check_parent(p, option)
    return p


def check_outputs_in(folder: Path, names: Iterable[str], option: str = "--out") -> None:
    """:func:`check_output` for each of ``names`` (file names with their endings) in ``folder`` that
    exists there already: what a command is about to write into a folder must be its own."""
    kinds = {s: k for k, (s, _, _) in OUTPUT_KINDS.items() if k in ("png", "pdf", "csv")}
    for name in names:
        p = folder / name
        if (p.exists() or p.is_symlink()) and Path(name).suffix in kinds:
            check_output(p, kinds[Path(name).suffix], option=option)


def write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` to ``path`` atomically (a temporary file beside it, then ``os.replace``),
    creating the folders of ``path`` that do not exist yet."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return path

"""Result files written while a run goes: ``trajectory.npz`` in chunks, and ``summary.json``.

Both are written under a temporary name and renamed into place, so a crash never leaves a
half-written file under the final name.
"""

from __future__ import annotations

import io
import json
import os
import struct
import tempfile
import zipfile
import zlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from .keys import DEFAULT_DIVERGENCE_BOUND
from .results import (
    MetricsAccumulator,
    SimulationResult,
    array_names,
    column_labels,
    column_units,
    control_arrays,
    jsonable,
)

_BLOCK = 1 << 20  # bytes copied at a time when the npz is assembled
#: Name prefix of the folder of a run's part files (``.trajectory-parts-<pid>-<random>``),
#: which earlier versions wrote (a folder taken for a run still removes them).
PARTS_PREFIX = ".trajectory-parts-"


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


#: Mode of the files written (what ``open`` would give: 0o666 less the umask).
FILE_MODE = 0o666 & ~_umask()


def atomic_write(path: Path, write: Callable[[Any], None], mode: str = "wb") -> None:
    """Write to a temporary file beside ``path`` and rename it into place (with the
    permissions a plain ``open`` would give, not mkstemp's 0o600)."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.fchmod(fd, FILE_MODE)
    try:
        with os.fdopen(fd, mode) as fh:
            write(fh)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _columns(chunk: SimulationResult) -> dict[str, np.ndarray]:
    return chunk.arrays()


def _pwrite(fd: int, data: Any, offset: int) -> None:
    """Write all of ``data`` at ``offset`` of file ``fd``."""
    view = memoryview(data)
    if view.nbytes == 0:  # an array of no columns (ABB's z)
        return
    view = view.cast("B")
    while view:
        n = os.pwrite(fd, view, offset)
        view, offset = view[n:], offset + n


#: The zip records NpzSink writes (the layouts of Python's zipfile; every member zip64).
_LOCAL = struct.Struct("<4s2B4HL2L2H")
_CENTRAL = struct.Struct("<4s4B4HL2L5H2L")
_END64 = struct.Struct("<4sQ2H2L4Q")
_LOCATOR64 = struct.Struct("<4sLQL")
_END = struct.Struct("<4s4H2LH")
_DOSDATE = (0 << 9) | (1 << 5) | 1  # 1980-01-01, 00:00 (the files' times are the folder's)
_FULL32 = 0xFFFFFFFF


def _npy_header(rows: int, cols: int, rows_max: int) -> bytes:
    """The ``.npy`` header of a (rows, cols) float64 array, as long as that of rows_max rows
    (padded with spaces, as numpy pads it), so that one can replace the other in place."""
    def header(r: int) -> bytes:
        buf = io.BytesIO()
        np.lib.format.write_array_header_1_0(buf, {"descr": "<f8", "fortran_order": False,
                                                   "shape": (r, cols)})
        return buf.getvalue()

    full, mine = header(rows_max), header(rows)
    if len(mine) == len(full):
        return mine
    pad = len(full) - len(mine)  # fewer digits: the same length, more spaces before "\n"
    return mine[:8] + struct.pack("<H", len(full) - 10) + mine[10:-1] + b" " * pad + b"\n"


#: zlib level of a deflated ``trajectory.npz`` (``output.trajectory_compression``): 1, the
#: fastest; level 6 takes 1.4x its time for the same size on these arrays
#: (bench/README.md).
DEFLATE_LEVEL = 1


class NpzSink:
    """Streams every array of a run to ``path`` (a ``.npz``) with memory bounded by one chunk.

    The archive is laid out when the run opens, one stored (uncompressed) zip64 member per
    array, sized for every row the run can have (``meta["rows"]``), and each chunk's rows are
    written straight to their place (and into each member's CRC-32) as they arrive: the
    bytes are written once, as one ``numpy.savez`` of the same arrays writes them.
    :meth:`close` fills in the members' headers and writes ``labels`` and ``units`` (JSON
    text: array name -> one name / SI unit per column), ``meta`` (JSON text: the run's
    metadata and resolved scenario, read back by :func:`fadi_mj.load_result`) and the zip
    directory; ``numpy.load`` reads it like any ``np.savez`` file. A run that stops early
    (diverged, interrupted) has fewer rows than laid out: then the members are copied into
    an archive of their own size. The archive is written under a temporary name beside
    ``path`` and renamed into place.

    With ``every`` = k > 1 it keeps the rows k j only (``output.trajectory_rate``; the
    metadata says ``trajectory_every``). A controller that runs at its own rate
    (``controller.rate``: every K-th step a sample, K > k) has its arrays
    (:func:`fadi_mj.results.control_arrays`) kept at its samples only, rows K j, with their
    times in ``t_control``; the metadata says ``control_arrays_every`` (K) and
    ``control_arrays``, and :func:`fadi_mj.load_result` holds them between the samples again,
    as the run gave them. With ``compress`` (``output.trajectory_compression
    = "deflate"``) :meth:`close` copies the members into a deflated archive (zlib level
    :data:`DEFLATE_LEVEL`, as ``numpy.savez_compressed`` writes; ``numpy.load`` reads
    either), one pass over the rows written.
    """

    def __init__(self, path: Path, every: int = 1, compress: bool = False) -> None:
        if every < 1:
            raise ValueError(f"every: must be >= 1 (keep every k-th row), got {every}")
        self.path = Path(path)
        self.every = int(every)
        self.compress = bool(compress)
        self._fd = -1
        self._tmp = ""
        #: per array: [offset of its local header, columns, CRC-32 so far, offset of its
        #: first row, bytes of its member, rows kept (every stride-th), rows laid out]
        self._members: dict[str, list[int]] = {}
        self._data_end = 0
        self.rows = 0
        self.rows_max = 0
        #: rows of the run written so far (every physics step's)
        self.steps = 0
        #: the controller's arrays kept at its samples (empty: every array at ``every``)
        self.control: tuple[str, ...] = ()
        self.control_every = 1

    def open(self, meta: dict[str, Any]) -> None:
        from .simulation import widths

        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, self._tmp = tempfile.mkstemp(dir=self.path.parent, prefix=f".{self.path.name}.",
                                         suffix=".tmp")
        os.fchmod(fd, FILE_MODE)
        self._fd = fd
        # Every array from the start, so a run stopped before its first chunk still has them
        # all (with 0 rows).
        cols = dict(widths(meta), d_hat=meta["n"])
        cols.update({f"extra_{k}": len(v) for k, v in meta.get("extra_labels", {}).items()})
        rows = int(meta["rows"])
        self.rows_max = -(-rows // self.every)
        ce = int(meta.get("control_every", 1))
        if ce > self.every:
            self.control_every = ce
            self.control = tuple(k for k in control_arrays(meta) if k in cols)
            cols["t_control"] = 1
        offset = 0
        order = (*array_names(meta), "t_control")
        for name in (*order, *sorted(k for k in cols if k not in order)):
            if name not in cols:
                continue
            c = cols[name]
            stride = self._stride(name)
            n = -(-rows // stride)
            header = _npy_header(n, c, n)
            data = offset + self._local_size(name) + len(header)
            size = len(header) + 8 * c * n
            _pwrite(fd, header, data - len(header))
            self._members[name] = [offset, c, zlib.crc32(header), data, size, stride, n]
            offset = data + 8 * c * n
        self._data_end = offset

    def _stride(self, name: str) -> int:
        """Rows of the run per row kept of array ``name``."""
        return (self.control_every if name == "t_control" or name in self.control
                else self.every)

    def _local_size(self, name: str) -> int:
        return _LOCAL.size + len(f"{name}.npy") + 20  # 20: the zip64 extra field

    def write(self, chunk: SimulationResult, start: int) -> None:
        arrays = _columns(chunk)
        if self.control:
            arrays["t_control"] = chunk.t
        for name, arr in arrays.items():
            member = self._members.get(name)
            if member is None:
                raise ValueError(f"trajectory.npz: {name} was not declared when the run "
                                 "opened")
            k = member[5]
            first = (-start) % k  # the chunk's first row of index k j
            row0 = (start + first) // k  # its row in the archive
            keep = np.ascontiguousarray(arr if k == 1 else arr[first::k], dtype="<f8")
            if keep.shape[0] == 0:
                continue
            if row0 + keep.shape[0] > member[6]:
                raise ValueError(f"trajectory.npz: more rows of {name} than the run's "
                                 f"{member[6]}")
            _pwrite(self._fd, keep, member[3] + 8 * member[1] * row0)
            member[2] = zlib.crc32(keep, member[2])
        self.steps = start + chunk.t.shape[0]
        self.rows = -(-self.steps // self.every)  # rows 0, k, 2k, ... below the end

    def abort(self) -> None:
        """Remove the temporary archive (a run that cannot finish its files leaves none)."""
        if self._fd >= 0:
            try:
                os.close(self._fd)
            except OSError:  # the disk that failed the writes may fail the close too
                pass
            self._fd = -1
        if self._tmp and os.path.exists(self._tmp):
            os.unlink(self._tmp)
        self._tmp = ""

    def close(self, meta: dict[str, Any]) -> None:
        labels, units = column_labels(meta), column_units(meta)
        kept = dict(meta, trajectory_every=self.every)
        if self.control:
            labels["t_control"], units["t_control"] = ["t"], ["s"]
            kept.update(control_arrays_every=self.control_every,
                        control_arrays=list(self.control))
        texts = [(name, _text_npy(text)) for name, text in (
            ("labels", json.dumps(labels)), ("units", json.dumps(units)),
            ("meta", json.dumps(jsonable(kept), default=str)))]
        try:
            if (all(-(-self.steps // mb[5]) == mb[6] for mb in self._members.values())
                    and not self.compress):
                self._finish(texts)
                os.close(self._fd)
                self._fd = -1
                os.replace(self._tmp, self.path)
                self._tmp = ""
            else:
                self._compact(texts)
        except BaseException:
            self.abort()
            raise
        self.abort()

    def _finish(self, texts: list[tuple[str, bytes]]) -> None:
        """Fill in the members' local headers, append the text members and the directory."""
        entries = []
        for name, (off, _, crc, _, size, _, _) in self._members.items():
            _pwrite(self._fd, self._local(name, crc, size), off)
            entries.append((name, off, crc, size))
        offset = self._data_end
        for name, data in texts:
            crc = zlib.crc32(data)
            _pwrite(self._fd, self._local(name, crc, len(data)) + data, offset)
            entries.append((name, offset, crc, len(data)))
            offset += self._local_size(name) + len(data)
        directory = _directory(entries, offset)
        _pwrite(self._fd, directory, offset)
        os.ftruncate(self._fd, offset + len(directory))

    @staticmethod
    def _local(name: str, crc: int, size: int) -> bytes:
        fname = f"{name}.npy".encode()
        return (_LOCAL.pack(b"PK\003\004", 45, 0, 0, 0, 0, _DOSDATE, crc, _FULL32, _FULL32,
                            len(fname), 20) + fname + struct.pack("<HHQQ", 1, 16, size, size))

    def _compact(self, texts: list[tuple[str, bytes]]) -> None:
        """A run shorter than laid out, or a deflated archive: the rows written, copied into
        an archive of their own size (with zipfile), under the final name."""
        src = self._fd
        how = (dict(compression=zipfile.ZIP_DEFLATED, compresslevel=DEFLATE_LEVEL)
               if self.compress else dict(compression=zipfile.ZIP_STORED))

        def write(zfh: Any) -> None:
            with zipfile.ZipFile(zfh, "w", allowZip64=True, **how) as zf:
                for name, (_, c, _, data, _, stride, _) in self._members.items():
                    rows = -(-self.steps // stride)
                    with zf.open(f"{name}.npy", "w", force_zip64=True) as out:
                        out.write(_npy_header(rows, c, rows))
                        pos, left = data, 8 * c * rows
                        while left > 0:
                            block = os.pread(src, min(left, _BLOCK), pos)
                            if not block:
                                raise OSError("trajectory.npz: its rows end early")
                            out.write(block)
                            pos, left = pos + len(block), left - len(block)
                for name, data in texts:
                    with zf.open(f"{name}.npy", "w") as out:
                        out.write(data)

        atomic_write(self.path, write)


def _text_npy(text: str) -> bytes:
    """``text`` as the ``.npy`` of a numpy text scalar (what numpy.load reads without
    pickle)."""
    buf = io.BytesIO()
    np.lib.format.write_array(buf, np.array(text))
    return buf.getvalue()


def _directory(entries: list[tuple[str, int, int, int]], offset: int) -> bytes:
    """The zip's central directory of ``entries`` (name, local header offset, CRC-32, size;
    stored, zip64) starting at ``offset``, and its zip64 and plain end records."""
    out = []
    for name, off, crc, size in entries:
        fname = f"{name}.npy".encode()
        extra = struct.pack("<HHQQQ", 1, 24, size, size, off)
        out.append(_CENTRAL.pack(b"PK\001\002", 45, 3, 45, 0, 0, 0, 0, _DOSDATE, crc, _FULL32,
                                 _FULL32, len(fname), len(extra), 0, 0, 0, 0o600 << 16,
                                 _FULL32) + fname + extra)
    central = b"".join(out)
    n, end64 = len(entries), offset + len(central)
    tail = (_END64.pack(b"PK\006\006", _END64.size - 12, 45, 45, 0, 0, n, n, len(central),
                        offset)
            + _LOCATOR64.pack(b"PK\006\007", 0, end64, 1)
            + _END.pack(b"PK\005\006", 0, 0, min(n, 0xFFFF), min(n, 0xFFFF), _FULL32,
                        _FULL32, 0))
    return central + tail


class SummarySink:
    """Accumulates the summary metrics while the run goes; writes ``summary.json`` at close."""

    def __init__(self, path: Path | None = None, extra_keys: tuple[str, ...] = (
            "scenario", "plant", "controller", "reading", "message", "dt", "horizon",
            "kernel", "kernel_note", "traceback")) -> None:
        self.path = Path(path) if path else None
        self.extra_keys = extra_keys
        self.summary: dict[str, Any] = {}
        self._acc: MetricsAccumulator | None = None

    def open(self, meta: dict[str, Any]) -> None:
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        bound = float(meta.get("divergence_bound", DEFAULT_DIVERGENCE_BOUND))
        self._acc = MetricsAccumulator(meta["n"], meta["M"], bound=bound,
                                       outputs=meta.get("chain_starts", [0]))

    def write(self, chunk: SimulationResult, start: int) -> None:
        self._acc.add(chunk)

    def close(self, meta: dict[str, Any]) -> None:
        self.summary = self._acc.summary(meta)
        self.summary.update({k: meta.get(k) for k in self.extra_keys})
        if self.path is not None:
            text = json.dumps(self.summary, indent=2) + "\n"
            atomic_write(self.path, lambda fh: fh.write(text), mode="w")

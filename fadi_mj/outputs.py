"""Result files written while a run goes: ``trajectory.npz`` in chunks, and ``summary.json``.

Both are written under a temporary name and renamed into place, so a crash never leaves a
half-written file under the final name.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from .results import (
    ARRAY_FIELDS,
    MetricsAccumulator,
    SimulationResult,
    column_labels,
    column_units,
    jsonable,
)

_BLOCK = 1 << 20  # bytes copied at a time when the npz is assembled
#: Name prefix of the folder of a run's part files (``.trajectory-parts-<pid>-<random>``).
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


class NpzSink:
    """Streams every array of a run to ``path`` (a ``.npz``) with memory bounded by one chunk.

    Each array goes to a raw part file as chunks arrive; :meth:`close` writes the ``.npy``
    headers for the rows actually written and copies the parts into the archive (stored,
    zip64), which ``numpy.load`` reads like any ``np.savez`` file. Beside the arrays: ``labels``
    and ``units`` (JSON text: array name -> one name / SI unit per column) and ``meta`` (JSON
    text: the run's metadata and resolved scenario), read back by
    :func:`fadi_mj.load_result`.
    """

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self._parts: dict[str, tuple[Any, int]] = {}
        self._dir: str | None = None
        self.rows = 0

    def open(self, meta: dict[str, Any]) -> None:
        from .simulation import widths

        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._dir = tempfile.mkdtemp(dir=self.path.parent, prefix=f"{PARTS_PREFIX}{os.getpid()}-")
        # Every array from the start, so a run stopped before its first chunk still has them
        # all (with 0 rows).
        cols = dict(widths(meta), d_hat=meta["n"])
        cols.update({f"extra_{k}": len(v) for k, v in meta.get("extra_labels", {}).items()})
        for name, c in cols.items():
            fh = open(os.path.join(self._dir, name), "wb")  # noqa: SIM115 - kept open
            self._parts[name] = (fh, c)

    def write(self, chunk: SimulationResult, start: int) -> None:
        for name, arr in _columns(chunk).items():
            if name not in self._parts:
                fh = open(os.path.join(self._dir, name), "wb")  # noqa: SIM115 - kept open
                self._parts[name] = (fh, arr.shape[1])
            self._parts[name][0].write(np.ascontiguousarray(arr, dtype="<f8"))  # no bytes copy
        self.rows = start + chunk.t.shape[0]

    def abort(self) -> None:
        """Remove the part files (a run that cannot finish its files leaves no temporaries)."""
        for fh, _ in self._parts.values():
            try:
                fh.close()
            except OSError:  # the disk that failed the writes may fail the flush too
                pass
        if self._dir:
            shutil.rmtree(self._dir, ignore_errors=True)
            self._dir = None

    def close(self, meta: dict[str, Any]) -> None:
        labels, units = column_labels(meta), column_units(meta)
        try:
            for fh, _ in self._parts.values():
                fh.close()

            def write(zfh: Any) -> None:
                with zipfile.ZipFile(zfh, "w", zipfile.ZIP_STORED, allowZip64=True) as zf:
                    for name in (*ARRAY_FIELDS, *sorted(k for k in self._parts
                                                        if k not in ARRAY_FIELDS)):
                        if name not in self._parts:
                            continue
                        cols = self._parts[name][1]
                        with zf.open(f"{name}.npy", "w", force_zip64=True) as out:
                            np.lib.format.write_array_header_1_0(
                                out, {"descr": "<f8", "fortran_order": False,
                                      "shape": (self.rows, cols)})
                            with open(os.path.join(self._dir, name), "rb") as src:
                                shutil.copyfileobj(src, out, _BLOCK)
                    # What the columns are and the run that made them (load_result reads
                    # them back): text arrays, which numpy.load reads without pickle.
                    for name, text in (("labels", json.dumps(labels)),
                                       ("units", json.dumps(units)),
                                       ("meta", json.dumps(jsonable(meta), default=str))):
                        with zf.open(f"{name}.npy", "w") as out:
                            np.lib.format.write_array(out, np.array(text))

            atomic_write(self.path, write)
        finally:
            if self._dir:
                shutil.rmtree(self._dir, ignore_errors=True)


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
        self._acc = MetricsAccumulator(meta["n"], meta["M"],
                                       bound=float(meta.get("divergence_bound", 1e6)),
                                       outputs=meta.get("chain_starts", [0]))

    def write(self, chunk: SimulationResult, start: int) -> None:
        self._acc.add(chunk)

    def close(self, meta: dict[str, Any]) -> None:
        self.summary = self._acc.summary(meta)
        self.summary.update({k: meta.get(k) for k in self.extra_keys})
        if self.path is not None:
            text = json.dumps(self.summary, indent=2) + "\n"
            atomic_write(self.path, lambda fh: fh.write(text), mode="w")

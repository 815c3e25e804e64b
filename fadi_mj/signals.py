"""Every rule about SIGINT and SIGTERM, in one module.

- A run (and the command line around it) ends on either signal like Ctrl-C, with its partial
  results written; the first signal restores the default handlers, so a second one aborts at
  once (:class:`interrupting`). A signal ignored when the program starts stays ignored: a
  POSIX shell starts a background job (``fadi-mj run ... &``, ``nohup``) with SIGINT ignored,
  so that the terminal's Ctrl-C does not reach it; SIGTERM still ends it.
- While a chunk of rows goes to the files, or a command's final files are written, a signal
  waits until the writes are complete (:class:`deferred_signals`,
  :class:`held_until_written`): no file is left half-written.
- :data:`STOP` records which signal asked for the stop, so an interrupt that library code
  swallowed (numba while it compiles) still ends the run at its next chunk, and the command
  line knows which exit status to give (:func:`exit_status`: 128 + the signal's number).
- The sweep's worker processes ignore SIGINT (:func:`ignore_interrupts`): Ctrl-C reaches the
  whole process group, and the sweep itself decides what it means.

The core, the plants and the loop know nothing of signals.
"""

from __future__ import annotations

import signal
import threading
from typing import Any

#: The signals a run ends on.
SIGNALS = (signal.SIGINT, signal.SIGTERM)


class StopRequest:
    """Which signal asked the run to stop (``signal``; None: none), and the last one this
    process received (``last``, ``"SIGINT"`` until one does: what an interrupt raised as
    ``KeyboardInterrupt`` by other means counts as)."""

    def __init__(self) -> None:
        self.signal: str | None = None
        self.last = "SIGINT"

    def set(self, name: str) -> None:
        self.signal = self.last = name

    def clear(self) -> None:
        self.signal = None

    def check(self) -> None:
        """Raise ``KeyboardInterrupt`` if a stop was asked for."""
        if self.signal is not None:
            raise KeyboardInterrupt


#: The stop request of the running process (see :class:`StopRequest`).
STOP = StopRequest()


def exit_status(name: str | None = None) -> int:
    """The exit status of a command ended by signal ``name`` (default :data:`STOP`'s last):
    128 + its number, as a shell reports a process the signal killed (130 for SIGINT, 143
    for SIGTERM)."""
    return 128 + int(signal.Signals[name or STOP.last])


def ignore_interrupts() -> None:
    """In a sweep's worker process: ignore SIGINT (the sweep's own process handles it)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


class deferred_signals:
    """Hold SIGINT and SIGTERM back while a chunk goes to the sinks.

    A signal that lands here is delivered (to the handler that was installed) when the block
    ends, so an interrupt never leaves one sink with a chunk that another lacks. Outside the
    main thread signals cannot be caught, and this does nothing. The handlers are put back
    whatever happens, also when a signal lands while they are swapped. A signal ignored when
    the block starts stays ignored.
    """

    SIGNALS = SIGNALS

    def __enter__(self) -> deferred_signals:
        self.pending: list[int] = []
        self.old: dict[int, Any] = {}
        if threading.current_thread() is threading.main_thread():
            try:
                for sig in self.SIGNALS:
                    old = signal.getsignal(sig)
                    if old is signal.SIG_IGN:  # ignored (a background job): stays so
                        continue
                    self.old[sig] = old
                    signal.signal(sig, lambda s, f: self.pending.append(s))
            except BaseException:  # a signal between the two swaps: undo them
                self._restore()
                raise
        return self

    def _restore(self, sigs: tuple[int, ...] | None = None) -> None:
        sigs = tuple(self.old) if sigs is None else sigs
        if sigs:
            try:
                signal.signal(sigs[0], self.old[sigs[0]])
            finally:  # the others too, even if a signal lands in between
                self._restore(sigs[1:])

    def __exit__(self, *exc: Any) -> None:
        self._restore()
        if self.pending and exc[0] is None:
            signal.raise_signal(self.pending[0])  # runs the restored handler now


class interrupting:
    """During a command: SIGINT and SIGTERM raise ``KeyboardInterrupt`` (a run then writes
    its partial results) and set :data:`STOP`; the first signal restores the default
    handlers, so a second one aborts at once. A signal ignored when the block starts stays
    ignored (N21). :attr:`received` says, after the block, which signal came in it."""

    def __enter__(self) -> interrupting:
        self.received: str | None = None
        self._old = {sig: signal.getsignal(sig) for sig in SIGNALS}
        STOP.clear()

        def handler(signum: int, frame: Any) -> None:
            STOP.set(signal.Signals(signum).name)  # seen by the run even if a library
            signal.signal(signal.SIGINT, signal.SIG_DFL)  # swallows the raise
            signal.signal(signal.SIGTERM, signal.SIG_DFL)
            raise KeyboardInterrupt

        for sig, old in self._old.items():
            if old is not signal.SIG_IGN:
                signal.signal(sig, handler)
        return self

    def __exit__(self, *exc: Any) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)
        self.received = STOP.signal  # the block's, not a later one's in this process
        STOP.clear()


class held_until_written:
    """A command's final writes (a sweep's table, a comparison's files): a SIGINT or SIGTERM
    that lands here waits until they are complete (:class:`deferred_signals`) and is then
    kept in :attr:`received`, not raised, so that the command says what it wrote and exits
    130/143 (N14: it printed 'nothing written' beside the files it had written)."""

    def __enter__(self) -> held_until_written:
        self.received: str | None = None
        self._sigs = interrupting().__enter__()
        self._defer = deferred_signals().__enter__()
        return self

    def __exit__(self, *exc: Any) -> None:
        try:
            self._defer.__exit__(*exc)  # a held signal is delivered now, to _sigs' handler
        except KeyboardInterrupt:
            pass
        finally:
            self._sigs.__exit__(None, None, None)
        self.received = self._sigs.received

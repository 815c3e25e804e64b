"""Generated blocks inside a hand-written Markdown document (docs/BASELINES.md,
docs/SAMPLED.md): each block is delimited by ``<!-- PREFIX:NAME -->`` and
``<!-- /PREFIX:NAME -->`` and only those are rewritten; a ``data`` block embeds the numbers
the others are rendered from, as JSON, so that a test can render them again and rerun the
study that measured them."""

from __future__ import annotations

import json
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any


class DocError(ValueError):
    """The document cannot take the generated blocks (a block's markers are missing)."""


class Blocks:
    """The generated blocks ``names`` (in document order) of the documents of one study."""

    def __init__(self, prefix: str, names: Sequence[str]) -> None:
        self.prefix, self.names = prefix, tuple(names)

    def start(self, name: str) -> str:
        return f"<!-- {self.prefix}:{name} -->"

    def end(self, name: str) -> str:
        return f"<!-- /{self.prefix}:{name} -->"

    def check(self, text: str, path: Path | str = "the document") -> None:
        """Raise :class:`DocError` unless every block's markers are in ``text``, once each,
        in order."""
        at = -1
        for name in self.names:
            s, e = text.count(self.start(name)), text.count(self.end(name))
            if s != 1 or e != 1:
                raise DocError(f"--docs: {path} must hold {self.start(name)} and "
                               f"{self.end(name)} once each (found {s} and {e})")
            i, j = text.index(self.start(name)), text.index(self.end(name))
            if not at < i < j:
                raise DocError(f"--docs: {path}: the block {name!r} is out of order (the "
                               f"blocks: {', '.join(self.names)})")
            at = j

    def fill(self, text: str, content: Mapping[str, str]) -> str:
        """``text`` with each block's content replaced."""
        for name, body in content.items():
            pat = re.compile(re.escape(self.start(name)) + r".*?" + re.escape(self.end(name)),
                             re.S)
            text = pat.sub(lambda _m, b=body, nm=name: f"{self.start(nm)}\n{b}\n{self.end(nm)}",
                           text)
        return text

    def text(self, text: str, name: str) -> str:
        """The content of one block of a written document."""
        return text.split(self.start(name) + "\n", 1)[1].split("\n" + self.end(name), 1)[0]

    @property
    def _data(self) -> tuple[str, str]:
        return f"<!-- {self.prefix}-data", f"{self.prefix}-data -->"

    def data(self, numbers: Any) -> str:
        """The ``data`` block's content: the numbers as JSON."""
        a, b = self._data
        return "\n".join([a, json.dumps(numbers, indent=1, sort_keys=True), b])

    def read_numbers(self, path: Path | str) -> Any:
        """The numbers embedded in a written document."""
        a, b = self._data
        return json.loads(Path(path).read_text().split(a, 1)[1].split(b, 1)[0])

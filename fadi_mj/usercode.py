"""Python code a scenario names (``system.kind = "module:function"``, ``controller.kind =
"module:NAME"``), found beside the scenario file first, then on ``sys.path``. Only ever
imported for a scenario run with ``--trust-code``."""

from __future__ import annotations

import importlib
import importlib.util
import sys
from pathlib import Path
from typing import Any


def untrusted(key: str, value: str) -> str:
    """The one line refusing code named in a scenario run without ``--trust-code``."""
    return (f"{key}: {value!r} names Python code to run; a scenario file is data that may "
            f"come from anyone, so fadi-mj runs code named in one only with --trust-code "
            f"(Python API: trust_code=True)")


def import_beside(mod_name: str, source: str) -> Any:
    """Module ``mod_name``: a file beside the scenario file ``source`` first (executed on
    each call, so that an edited file is read again), then an importable module."""
    here = Path(source).resolve().parent if source and Path(source).suffix == ".toml" else None
    if here is not None and (here / f"{mod_name.split('.')[0]}.py").is_file():
        path = here / f"{mod_name.replace('.', '/')}.py"
        if path.is_file():
            spec = importlib.util.spec_from_file_location(mod_name, path)
            module = importlib.util.module_from_spec(spec)
            module.__fadi_beside__ = str(path)  # not importable by name elsewhere
            sys.modules[mod_name] = module
            spec.loader.exec_module(module)
            return module
    return importlib.import_module(mod_name)

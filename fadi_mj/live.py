"""Live streaming to a Rerun viewer, checked before a run so that it can never block one.

No ``rerun`` here (the CLI checks a URL before anything is imported or run); the recording
(:mod:`fadi_mj.recording`) asks :func:`viewer_problem` before it adds a live sink.
"""

from __future__ import annotations

import os
import re
import socket
import sys

#: The viewer Rerun spawns and ``--connect`` alone reaches (Rerun's default gRPC URL).
DEFAULT_URL = "rerun+http://127.0.0.1:9876/proxy"
#: How long a probe of the viewer's port may take [s].
PROBE_TIMEOUT = 0.5
_URL = re.compile(r"^(?P<scheme>rerun(\+https?)?)://(?P<host>\[[0-9A-Fa-f:.]+\]|[^/:\s\[\]]+)"
                  r"(:(?P<port>\d{1,5}))?(/proxy)?/?$")


def parse_url(url: str) -> tuple[str, int]:
    """(host, port) of a Rerun gRPC URL such as ``rerun+http://127.0.0.1:9876/proxy``.

    Raises
    ------
    ValueError
        Not such a URL (one line, with the expected form).
    """
    m = _URL.match(url or "")
    port = int(m.group("port")) if m and m.group("port") else None
    if m is None or (port is not None and not 0 < port < 65536):
        raise ValueError(f"{url!r} is not a Rerun viewer URL (expected "
                         f"rerun+http://HOST:PORT/proxy, e.g. {DEFAULT_URL})")
    if port is None:
        port = 443 if m.group("scheme") == "rerun+https" else 9876
    return m.group("host").strip("[]"), port


def reachable(host: str, port: int, timeout: float = PROBE_TIMEOUT) -> bool:
    """Whether something accepts TCP connections at host:port within ``timeout`` [s]."""
    try:
        with socket.create_connection((host, port), timeout=timeout):
            return True
    except OSError:
        return False


def viewer_problem(url: str) -> str:
    """Why nothing can be streamed to ``url`` ('' where a viewer listens there)."""
    host, port = parse_url(url)
    if not reachable(host, port):
        return f"no Rerun viewer answers at {url}"
    return ""


def display_problem() -> str:
    """Why a viewer window cannot be spawned here ('' where it can): Linux without X11 or
    Wayland has no display for it."""
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY")
                                                 or os.environ.get("WAYLAND_DISPLAY")):
        return "no display to spawn a viewer on (DISPLAY and WAYLAND_DISPLAY are unset)"
    return ""

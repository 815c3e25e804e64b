"""The golden cases: every shipped scenario, on each plant it runs on, with each option varied.

The cases are generated (not a hand-kept list) from the shipped scenarios and from
:data:`VARIANTS`: each scenario's own settings (``base``), then one option changed at a time.
Horizons are short but pass the start-up transients: 20 ms of the numerical example (its
saturated transient ends at 11.4 ms, 2,000 steps at 1e-5 s) and 0.25 s of the arm (2,500 steps
at 1e-4 s, past the first peak of u at about 50 ms).

A golden holds, per case, the status, the message, the row count, a SHA-256 of every array
(little-endian float64, every NaN made the one canonical quiet NaN first: the NaN sign bit is
not a result; 64 bits of it) and five sample rows of every array, side by side in one matrix,
which say how large a difference is when a hash differs.
"""

from __future__ import annotations

import hashlib
import math

import numpy as np

#: The discretizations the goldens were recorded with (the defaults then; the observers'
#: default is `implicit` since), set before each variant's own overrides.
PINNED = ["observer.discretization=euler", "controller.discretization=euler"]
#: One option changed at a time, as scenario overrides; ``{n}`` is the system order.
VARIANTS: dict[str, list[str]] = {
    "base": [],
    "abb": ["controller.kind=abb"],
    "abb_virtual": ["controller.kind=abb", "controller.reading=virtual"],
    "virtual": ["controller.reading=virtual"],
    "taylor": ["observer.discretization=taylor"],
    "clamp": ["controller.antiwindup=clamp"],
    "backcalc_no_omega": ["controller.antiwindup=backcalc", "controller.omega=false"],
    "random_noise": ["noise.seed=3"],  # + noise.n drawing randn() and rand(), see cases()
    # added after the goldens were recorded (no golden: compiled and Python path compared)
    "implicit": ["observer.discretization=implicit", "controller.discretization=implicit"],
    "updated": ["observer.discretization=implicit", "controller.discretization=implicit",
                "controller.applied=updated"],
    # the scenario's own discretizations, not PINNED: the loops every other test and a
    # user's first run compile (implicit observers, the scenario's controller step)
    "default": [],
}
#: Variants that keep the scenario's own discretizations (PINNED is not applied).
UNPINNED = ("default",)
#: Horizon [s] per system kind (others: the arm's).
HORIZON = {"numerical": 0.02, "arm": 0.25}


def random_noise(n: int) -> str:
    """A noise.n value drawing both random functions on every channel."""
    terms = ['"1e-3*randn() + 5e-4*(rand() - 0.5)"' for _ in range(n)]
    return "noise.n=[" + ", ".join(terms) + "]"


def cases(scenarios: dict[str, tuple[str, int, tuple[str, ...]]]
          ) -> list[tuple[str, str, list[str]]]:
    """(case id, scenario name, overrides) for ``scenarios``: name -> (system kind, order n,
    the plants it runs on). Each runs on every plant of its system."""
    out = []
    for name, (kind, n, plants) in sorted(scenarios.items()):
        for plant in sorted(plants, reverse=True):
            for var, sets in VARIANTS.items():
                sets = [f"horizon={HORIZON.get(kind, HORIZON['arm'])}", f"plant.kind={plant}",
                        *([] if var in UNPINNED else PINNED), *sets]
                if var == "random_noise":
                    sets.append(random_noise(n))
                out.append((f"{name}-{plant}-{var}", name, sets))
    return out


def canonical(arr: np.ndarray) -> np.ndarray:
    """``arr`` as contiguous little-endian float64 with every NaN the canonical quiet NaN."""
    a = np.ascontiguousarray(arr, dtype="<f8").copy()
    a[np.isnan(a)] = math.nan
    return a


def digest(arr: np.ndarray) -> str:
    """The first 16 hex digits (64 bits) of the SHA-256 of :func:`canonical` ``arr`` and its
    shape: enough to tell two arrays apart, short enough to keep the goldens small."""
    a = canonical(arr)
    h = hashlib.sha256(repr(a.shape).encode())
    h.update(a.tobytes())
    return h.hexdigest()[:16]


def sample_rows(rows: int) -> list[int]:
    """The rows kept to size a difference: second, quarter, half, three quarters, last."""
    if rows == 0:
        return []
    return sorted({min(1, rows - 1), rows // 4, rows // 2, (3 * rows) // 4, rows - 1})

"""Controllers as parts of the closed loop (:mod:`fadi_mj.parts`).

:func:`part_of` gives the part of a controller object: the ADI controller of the core
(:class:`fadi_mj.core.adi.ADIController`: FADI and ABB) is wrapped by
:class:`~fadi_mj.controllers.adi.AdiPart`; any other object is a part where it has
``loop_part()`` (or is one already: it has ``loop_code``).
"""

from __future__ import annotations

from typing import Any


def part_of(controller: Any) -> Any:
    """The loop part of ``controller`` (raises TypeError for an object that is none)."""
    from ..core.adi import ADIController

    if isinstance(controller, ADIController):
        cached = getattr(controller, "_loop_part", None)
        if cached is None:
            from .adi import AdiPart

            cached = controller._loop_part = AdiPart(controller)
        return cached
    if hasattr(controller, "loop_part"):
        return controller.loop_part()
    if all(hasattr(controller, a) for a in ("loop_code", "loop_args", "blocks", "system")):
        return controller
    raise TypeError(f"{type(controller).__name__} is not a controller of the closed loop: it "
                    f"needs loop_part(), or loop_code(), loop_args(), blocks() and system "
                    f"(fadi_mj.parts)")

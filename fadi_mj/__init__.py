"""fadi-mj: FTDO-based approximate dynamic inversion (Yang & Pei 2020) on MuJoCo physics.

The Python API (docs/api.md)::

    import fadi_mj
    r = fadi_mj.run(fadi_mj.load("numerical", overrides={"controller.eps": 0.002}))
    r.to_pandas()      # labelled columns (pandas installed)

The control core (:mod:`fadi_mj.core`) imports numpy and math only (numba, where installed,
compiles its functions); MuJoCo is imported by the MuJoCo plant code
(:mod:`fadi_mj.plants.mujoco_common`, the domains' ``mujoco_plant``) and Rerun by
:mod:`fadi_mj.recording`, on demand.
"""

from ._version import __version__
from .api import (  # noqa: E402
    Diverged,
    Interrupted,
    RunError,
    RunFailed,
    benchmark,
    compare,
    load,
    load_recording,
    load_result,
    run,
    sweep,
    tune,
)
from .core import (  # noqa: E402
    ADIController,
    AntiWindup,
    ControllerGains,
    FTDOBank,
    PureFeedbackSystem,
    Reference,
    abb_controller,
    constant_reference,
    fadi_controller,
    sat,
    sine_reference,
)
from .domains.arm.model import ArmParameters, arm_system  # noqa: E402
from .domains.numerical.model import NumericalParameters, numerical_system  # noqa: E402
from .plants.analytic import AnalyticPlant  # noqa: E402
from .results import SimulationResult, summary_metrics  # noqa: E402
from .scenario import Scenario, ScenarioError  # noqa: E402
from .simulation import simulate  # noqa: E402

__all__ = [
    "ADIController",
    "Diverged",
    "Interrupted",
    "RunError",
    "RunFailed",
    "Scenario",
    "ScenarioError",
    "benchmark",
    "compare",
    "load",
    "load_recording",
    "load_result",
    "run",
    "sweep",
    "tune",
    "AnalyticPlant",
    "AntiWindup",
    "ArmParameters",
    "ControllerGains",
    "FTDOBank",
    "NumericalParameters",
    "PureFeedbackSystem",
    "Reference",
    "SimulationResult",
    "__version__",
    "abb_controller",
    "arm_system",
    "constant_reference",
    "fadi_controller",
    "numerical_system",
    "sat",
    "simulate",
    "sine_reference",
    "summary_metrics",
]

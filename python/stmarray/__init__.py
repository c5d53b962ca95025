"""stmarray: orchestrate arrays of MEMS STM tips with constant-di/dz feedback.

The C++ core (``stmarray._core``) does the sample-synchronous work; this package adds NumPy
records, keyword arguments with units, progress bars, plots and a command-line tool.

>>> import stmarray as sa
>>> array = sa.Array.simulated(n_tips=1, seed=7)
>>> array.approach(setpoint_A=0.5e-9, bias_V=-2.5)
>>> array.switch_to_didz()
>>> record = array.run(seconds=0.5)
"""

from . import _core
from ._core import (
    ActuatorKind,
    CorrugatedSurface,
    CorrugatedSurfaceParams,
    Detection,
    FrequencyPlan,
    InfeasiblePlanError,
    LoopEvent,
    TipStatus,
    ZMode,
)
from .array import Array, ApproachReport, Record, SwitchOverReport, TipView
from .dsp import LockIn, LockInResult, NotchBank
from .surfaces import Surface
from . import io
from . import scan
from .scan import ScanResult, ScanTile
from .stitching import Mosaic, PairMatch, StitchSummary, Tile, TileTransform, WindowMatch, stitch

__version__ = _core.version()

__all__ = [
    "Array",
    "ApproachReport",
    "ActuatorKind",
    "CorrugatedSurface",
    "CorrugatedSurfaceParams",
    "Detection",
    "FrequencyPlan",
    "InfeasiblePlanError",
    "LockIn",
    "LockInResult",
    "LoopEvent",
    "NotchBank",
    "Record",
    "ScanResult",
    "ScanTile",
    "Surface",
    "SwitchOverReport",
    "TipStatus",
    "TipView",
    "ZMode",
    "Mosaic",
    "PairMatch",
    "StitchSummary",
    "Tile",
    "TileTransform",
    "WindowMatch",
    "io",
    "scan",
    "stitch",
]

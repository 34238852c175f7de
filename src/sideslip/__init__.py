"""sideslip: body sideslip angle, tire force and friction-use estimation for cars.

The public API is imported lazily so that ``import sideslip`` and the CLI start fast.
"""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

_EXPORTS = {
    "simulate": "sideslip.api",
    "read": "sideslip.api",
    "estimate": "sideslip.api",
    "estimate_to_file": "sideslip.api",
    "evaluate": "sideslip.api",
    "batch": "sideslip.scale.batch_run",
    "campaign": "sideslip.scale.campaign",
    "identify": "sideslip.identification",
    "OnlineEstimator": "sideslip.online",
    "METHODS": "sideslip.methods",
    "DEFAULT_METHOD": "sideslip.methods",
    "load_vehicle": "sideslip.params.loader",
    "available_presets": "sideslip.params.loader",
    "VehicleParams": "sideslip.params.vehicle",
    "BodyParams": "sideslip.params.vehicle",
    "TireParams": "sideslip.params.vehicle",
    "NoiseSpec": "sideslip.params.noise",
    "Recording": "sideslip.recording",
    "Estimates": "sideslip.estimates",
    "Metrics": "sideslip.metrics",
    "SideslipError": "sideslip.errors",
}

__all__ = [
    "DEFAULT_METHOD",
    "METHODS",
    "BodyParams",
    "Estimates",
    "Metrics",
    "NoiseSpec",
    "OnlineEstimator",
    "Recording",
    "SideslipError",
    "TireParams",
    "VehicleParams",
    "__version__",
    "available_presets",
    "batch",
    "campaign",
    "estimate",
    "estimate_to_file",
    "evaluate",
    "identify",
    "load_vehicle",
    "read",
    "simulate",
]

if TYPE_CHECKING:
    from sideslip.api import estimate, estimate_to_file, evaluate, read, simulate
    from sideslip.errors import SideslipError
    from sideslip.estimates import Estimates
    from sideslip.identification import identify
    from sideslip.methods import DEFAULT_METHOD, METHODS
    from sideslip.metrics import Metrics
    from sideslip.online import OnlineEstimator
    from sideslip.params.loader import available_presets, load_vehicle
    from sideslip.params.noise import NoiseSpec
    from sideslip.params.vehicle import BodyParams, TireParams, VehicleParams
    from sideslip.recording import Recording
    from sideslip.scale.batch_run import batch
    from sideslip.scale.campaign import campaign


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'sideslip' has no attribute '{name}'")
    value = getattr(import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    # the lazy exports are not in globals() until first used: list them too (tab completion)
    return sorted({*globals(), *__all__})

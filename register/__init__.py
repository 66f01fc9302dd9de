"""Registration of a moving image onto a fixed one, same- or multi-modal, on AHFD features.

>>> import register
>>> result = register.register(fixed, moving)          # doctest: +SKIP
>>> result.status, result.model, result.matrix         # doctest: +SKIP
>>> result.transform.save("transform.json")            # doctest: +SKIP
>>> register.Transform.load("transform.json").inverse_points(xy_fixed)  # doctest: +SKIP
"""

from .config import LOCAL_MODES, MODALITIES, MODELS, REFINEMENTS, LocalConfig, RegisterConfig
from .errors import RegisterError
from .local import LOCAL_MODELS, LocalFit
from .pipeline import register
from .transform import Transform
from .types import TRE, Overlap, Registration
from .warp import LocalWarp

__all__ = [
    "LOCAL_MODELS",
    "LOCAL_MODES",
    "MODALITIES",
    "MODELS",
    "REFINEMENTS",
    "TRE",
    "LocalConfig",
    "LocalFit",
    "LocalWarp",
    "Overlap",
    "RegisterConfig",
    "RegisterError",
    "Registration",
    "Transform",
    "register",
]

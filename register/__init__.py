"""Registration of a moving image onto a fixed one, same- or multi-modal, on AHFD features.

>>> import register
>>> result = register.register(fixed, moving)          # doctest: +SKIP
>>> result.status, result.model, result.matrix         # doctest: +SKIP
"""

from .config import MODALITIES, MODELS, REFINEMENTS, RegisterConfig
from .errors import RegisterError
from .pipeline import register
from .types import TRE, Overlap, Registration

__all__ = [
    "MODALITIES",
    "MODELS",
    "REFINEMENTS",
    "TRE",
    "Overlap",
    "RegisterConfig",
    "RegisterError",
    "Registration",
    "register",
]

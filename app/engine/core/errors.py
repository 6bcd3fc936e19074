"""Engine errors, in the user's terms.

Every error subclasses a builtin (mostly ``ValueError``) so that the engine is usable
without hilstab's service, and carries a ``field`` naming the offending input where
there is one. The service maps these classes to HTTP answers in one place.
"""

from __future__ import annotations


class EngineError(ValueError):
    """Base class: a request the engine cannot honour, with the input at fault.

    Parameters
    ----------
    detail
        What is wrong, in words a rig engineer understands.
    field
        The request field at fault (``"B"``, ``"omega_rad_s"``), or None.
    """

    #: Short machine-readable name used as ``error`` in API answers.
    code = "InvalidInput"

    def __init__(self, detail: str, field: str | None = None) -> None:
        super().__init__(detail)
        self.detail = detail
        self.field = field


class DimensionMismatchError(EngineError):
    """Matrices or vectors whose shapes do not fit together."""

    code = "DimensionMismatch"


class NonFiniteError(EngineError):
    """NaN or infinite entries where finite numbers are needed."""

    code = "NonFiniteValue"


class UnknownChannelError(EngineError):
    """An input or output name the model or measurement does not have."""

    code = "UnknownChannel"


class InvalidParameterError(EngineError):
    """A parameter outside its physical or numerical range."""

    code = "InvalidParameter"


class UnstableModelError(EngineError):
    """An analysis that needs a stable model was given an unstable one."""

    code = "UnstableModel"


class InfeasibleError(EngineError):
    """An optimisation problem (LMI, calibration) with no feasible point."""

    code = "Infeasible"


class NotConvergedError(EngineError):
    """An iterative method that did not reach its tolerance."""

    code = "NotConverged"

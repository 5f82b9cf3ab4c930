"""Errors a user can act on: re-exported from the ground floor, :mod:`coefpack.errors`.

Kept so that ``coefpack.pipeline.errors`` and the pipeline's relative imports stay valid;
new code imports :mod:`coefpack.errors`.
"""

from coefpack.errors import CoefpackError, DataError, FitError, ModelMissingError, PackError

__all__ = ["CoefpackError", "DataError", "FitError", "PackError", "ModelMissingError"]

"""cstrctl: neural NARX identification and model predictive control of a nonlinear CSTR."""

from importlib.metadata import PackageNotFoundError, version

from cstrctl.plant import CSTR, CSTRParams, SteadyState

try:
    __version__ = version("cstrctl")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0"

__all__ = ["CSTR", "CSTRParams", "SteadyState", "__version__"]

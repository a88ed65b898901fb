"""Controllers behind one protocol (:class:`Controller`)."""

from cstrctl.controllers.base import Controller, ControllerError, StepInfo
from cstrctl.controllers.open_loop import OpenLoop
from cstrctl.controllers.pi import PIController, SIMCTuning, simc_tuning

__all__ = ["Controller", "ControllerError", "OpenLoop", "PIController", "SIMCTuning", "StepInfo",
           "simc_tuning"]

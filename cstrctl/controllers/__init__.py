"""Controllers behind one protocol (:class:`Controller`)."""

from cstrctl.controllers.base import Controller, ControllerError, StepInfo

__all__ = ["Controller", "ControllerError", "StepInfo"]

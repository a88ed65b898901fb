"""Controllers behind one protocol (:class:`Controller`)."""

from cstrctl.controllers._cost import MPCConfig, MPCSolution
from cstrctl.controllers.base import Controller, ControllerError, StepInfo
from cstrctl.controllers.lmpc import LinearMPC, LinearMPCConfig
from cstrctl.controllers.nmpc import IdealNMPC, NMPCConfig
from cstrctl.controllers.nnmpc import NNMPC, NNMPCConfig
from cstrctl.controllers.open_loop import OpenLoop
from cstrctl.controllers.pi import PIController, SIMCTuning, simc_tuning

__all__ = ["NNMPC", "Controller", "ControllerError", "IdealNMPC", "LinearMPC", "LinearMPCConfig",
           "MPCConfig", "MPCSolution", "NMPCConfig", "NNMPCConfig", "OpenLoop", "PIController",
           "SIMCTuning", "StepInfo", "simc_tuning"]

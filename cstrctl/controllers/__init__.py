"""Controllers behind one protocol (:class:`Controller`).

- ``base``: the protocol; ``config``: the settings every MPC shares;
- ``nnmpc``, ``lmpc``, ``nmpc``, ``pi``, ``open_loop``: one controller each;
- ``estimators``: the Kalman filter and output-bias estimators the MPCs use;
- private: ``_cost`` (the cost ``J``), ``_receding`` (the receding-horizon step),
  ``_optimisers`` (the five methods), ``_qp`` (a box QP), ``_threads`` (BLAS threads),
  ``_history`` (most-recent-last histories), ``_reachable`` (the peak guards; their
  :class:`ReachabilityWarning` is public).
"""

from cstrctl.controllers._reachable import ReachabilityWarning
from cstrctl.controllers._receding import MPCSolution
from cstrctl.controllers.base import Controller, ControllerError, StepInfo
from cstrctl.controllers.config import MPCConfig
from cstrctl.controllers.lmpc import LinearMPC, LinearMPCConfig
from cstrctl.controllers.nmpc import IdealNMPC, NMPCConfig
from cstrctl.controllers.nnmpc import NNMPC, NNMPCConfig
from cstrctl.controllers.open_loop import OpenLoop
from cstrctl.controllers.pi import PIController, SIMCTuning, simc_tuning

__all__ = ["NNMPC", "Controller", "ControllerError", "IdealNMPC", "LinearMPC", "LinearMPCConfig",
           "MPCConfig", "MPCSolution", "NMPCConfig", "NNMPCConfig", "OpenLoop", "PIController",
           "ReachabilityWarning", "SIMCTuning", "StepInfo", "simc_tuning"]

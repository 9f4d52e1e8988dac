"""The cascade controller: 2-DOF PID (eq. 21), Smith predictor (eq. 22), air and face loops."""
from .cascade import (AirLoop, AirLoopParams, Branch, CascadeController, CascadeParams,
                      DutyFeedforward, FaceLoop, FaceLoopParams, LoopSnapshot, LoopTuning)
from .pid import PidParams, PidTerms, TwoDofPid
from .smith import SmithPredictor

__all__ = ['AirLoop', 'AirLoopParams', 'Branch', 'CascadeController', 'CascadeParams',
           'DutyFeedforward', 'FaceLoop', 'FaceLoopParams', 'LoopSnapshot', 'LoopTuning', 'PidParams', 'PidTerms',
           'TwoDofPid', 'SmithPredictor']

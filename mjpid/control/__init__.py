"""Controllers behind one interface (`Controller`): the static cascaded PID and, in
`mjpid.learning`, the adaptive (self-tuning) PID."""

from mjpid.control.base import AXES, Controller, ControlOutput
from mjpid.control.gains import CascadeDesign, LoopDesign
from mjpid.control.pid import CascadePID

__all__ = ["AXES", "CascadeDesign", "CascadePID", "ControlOutput", "Controller", "LoopDesign"]

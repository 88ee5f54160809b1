"""Pure LC-NS-KMP math: demonstrations, GMM/GMR, KMP family, receding-horizon stepper."""
from kgrl_drake.kmp.demonstrations import Demonstrations

__all__ = ["Demonstrations"]

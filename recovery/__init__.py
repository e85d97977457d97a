"""ugv-recovery: bring a crawler UGV back onto its carrier with one monocular camera.

This package import stays light: onnxruntime, gtsam, casadi and torch are imported only by the
modules that need them.
"""

__version__ = "0.1.0"

"""State estimation: attitude filter + position/velocity Kalman filter -> NavState."""

from fcu.core.estimator.estimator import Estimator, EstimatorConfig
from fcu.core.estimator.navstate import NavHealth, NavState

__all__ = ["Estimator", "EstimatorConfig", "NavHealth", "NavState"]

"""flatlab: differential flatness for differential-drive robots.

Trajectory planning in flat outputs, flatness-based tracking, and leader-follower
formation control of unicycle robots, reproducing and checking "Multiple Mobile
Robotic Formation Control Based on Differential Flatness".

The most used names are re-exported here; each module's docstring explains its
part of the pipeline::

    scenario -> trajectory -> formation -> tracking -> flatness -> models -> simulate -> metrics
"""

from .flatness import UnicycleFlatSystem, flat_to_state, state_to_flat
from .formation import Follower, Formation
from .params import RobotParams
from .paths import FlatPath, circle, lemniscate, waypoints
from .simulate import (
    FormationResult,
    Plant,
    TrackingResult,
    simulate_formation,
    simulate_open_loop,
    simulate_tracking,
)
from .tracking import ControllerConfig, FlatGains, Gains
from .trajectory import PolynomialTrajectory, feasibility, fit_to_limits, rest_to_rest

__version__ = "0.1.0"

__all__ = [
    "ControllerConfig",
    "FlatGains",
    "FlatPath",
    "Follower",
    "Formation",
    "FormationResult",
    "Gains",
    "Plant",
    "PolynomialTrajectory",
    "RobotParams",
    "TrackingResult",
    "UnicycleFlatSystem",
    "circle",
    "feasibility",
    "fit_to_limits",
    "flat_to_state",
    "lemniscate",
    "rest_to_rest",
    "simulate_formation",
    "simulate_open_loop",
    "simulate_tracking",
    "state_to_flat",
    "waypoints",
]

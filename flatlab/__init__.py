"""flatlab: differential flatness for differential-drive robots.

Trajectory planning in flat outputs, flatness-based tracking, and leader-follower
formation control of unicycle robots, reproducing and checking "Multiple Mobile
Robotic Formation Control Based on Differential Flatness".

The most used names are re-exported here; each module's docstring explains its
part of the pipeline::

    scenario -> trajectory -> formation -> tracking -> flatness -> models -> simulate -> metrics
"""

import importlib
import importlib.util

__version__ = "0.1.0"

#: Where each re-exported name lives. The modules load on first use of a name (PEP 562),
#: so ``import flatlab`` and the ``flatlab`` command start without numpy's, scipy's or
#: python-control's import time; ``flatlab.cli`` installs its signal handlers first.
_HOME = {
    "ControllerConfig": "tracking",
    "FlatGains": "tracking",
    "FlatPath": "paths",
    "Follower": "formation",
    "Formation": "formation",
    "FormationResult": "simulate",
    "Gains": "tracking",
    "Plant": "simulate",
    "PolynomialTrajectory": "trajectory",
    "RobotParams": "params",
    "TrackingResult": "simulate",
    "UnicycleFlatSystem": "flatness",
    "circle": "paths",
    "feasibility": "trajectory",
    "fit_to_limits": "trajectory",
    "flat_to_state": "flatmaps",
    "lemniscate": "paths",
    "rest_to_rest": "trajectory",
    "simulate_formation": "simulate",
    "simulate_open_loop": "simulate",
    "simulate_tracking": "simulate",
    "state_to_flat": "flatmaps",
    "waypoints": "paths",
}


def __getattr__(name: str):
    home = _HOME.get(name)
    if home is not None:
        value = getattr(importlib.import_module(f"{__name__}.{home}"), name)
    elif not name.startswith("_") and importlib.util.find_spec(f"{__name__}.{name}"):
        value = importlib.import_module(f"{__name__}.{name}")  # flatlab.paths after import flatlab
    else:
        raise AttributeError(f"module 'flatlab' has no attribute {name!r}")
    globals()[name] = value  # the next lookup is a plain attribute
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_HOME))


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

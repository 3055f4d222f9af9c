"""The old path of :mod:`flatlab.sim.mujoco`, kept for one release.

``import flatlab.mujoco_plant`` gives the module :mod:`flatlab.sim.mujoco` itself (the same
object, so its names and anything set on it are shared).
"""

import sys

from .sim import mujoco

sys.modules[__name__] = mujoco

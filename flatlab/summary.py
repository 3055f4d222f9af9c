"""The old path of :mod:`flatlab.sim.summary`, kept for one release.

``import flatlab.summary`` gives the module :mod:`flatlab.sim.summary` itself (the same
object, so its names and anything set on it are shared).
"""

import sys

from .sim import summary

sys.modules[__name__] = summary

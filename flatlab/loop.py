"""The old path of :mod:`flatlab.sim.loop`, kept for one release.

``import flatlab.loop`` gives the module :mod:`flatlab.sim.loop` itself (the same
object, so its names and anything set on it are shared).
"""

import sys

from .sim import loop

sys.modules[__name__] = loop

"""The old path of :mod:`flatlab.sim.parts`, kept for one release.

``import flatlab.engine`` gives the module :mod:`flatlab.sim.parts` itself (the same
object, so its names and anything set on it are shared).
"""

import sys

from .sim import parts

sys.modules[__name__] = parts

"""The old path of :mod:`flatlab.sim.fused`, kept for one release.

``import flatlab.kernel`` gives the module :mod:`flatlab.sim.fused` itself (the same
object, so its names and anything set on it are shared).
"""

import sys

from .sim import fused

sys.modules[__name__] = fused

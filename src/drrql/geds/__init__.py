"""The accurate hose: a 2-D Geometrically Exact Dynamic Spline (GEDS) model (docs/spec.md §4).

:class:`GedsHose` and :class:`HoseParams` (:mod:`drrql.geds.model`) over the compiled kernels of
:mod:`drrql.geds.kernels` and the B-spline tables of :mod:`drrql.geds.spline`.
"""

from .model import GedsHose, HoseParams

__all__ = ["GedsHose", "HoseParams"]

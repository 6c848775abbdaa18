"""The hits stage's interface: hit kinds, the primitive tables, `Hits`, and the two queries.

In the manner of pbrt-v4's ``WavefrontAggregate``: the depth loop sees only this. All arrays
are float64 in the scene's normalised space (tracer/world.py). The one implementation is the
compiled kernel (tracer/native/hits.py on tracer/native/kernel.c), which mirrors the float64
reference formulas of tracer/geometry/*.py operation for operation; it also runs local shading
fused with its shadow rays (NativeHits.shade, which tracer/shading.py calls).

Primitive ids: a ray's ``origin`` names the surface it leaves so that the stage never reports
that surface again on its outer side (a triangle: on either side): spheres ``[0, S)``, cones
``[S, S + C)``, non-convex polygons ``[S + C, A)``, exact triangles ``A + f``; ``-1`` for none
(eye rays, and rays leaving a plane, which a ray leaving it can never meet again).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from .geometry.polygon import Polygons

MISS, PLANE, TRIANGLE, SPHERE, CONE, POLYGON = 0, 1, 2, 3, 4, 5  # hit kinds


@dataclass
class Primitives:
    """Every primitive of a scene by kind, with its material and what shading needs of it.

    Convex polygons are exact triangle fans among the triangles; non-convex ones keep the seeds'
    crossing test (`polys`)."""

    plane_point: np.ndarray  # (P, 3)
    plane_normal: np.ndarray  # (P, 3) unit
    plane_mat: np.ndarray  # (P,) material index
    tri_corners: np.ndarray  # (T, 3, 3) exact triangles
    tri_ng: np.ndarray  # (T, 3) unit geometric (winding) normal
    tri_vn: np.ndarray  # (T, 3, 3) unit vertex normals (ng three times where none are given)
    tri_mat: np.ndarray  # (T,)
    sph_center: np.ndarray  # (S, 3)
    sph_radius: np.ndarray  # (S,)
    sph_mat: np.ndarray  # (S,)
    cone_base: np.ndarray  # (C, 3)
    cone_axis: np.ndarray  # (C, 3) unit
    cone_height: np.ndarray  # (C,)
    cone_r0: np.ndarray  # (C,)
    cone_slope: np.ndarray  # (C,) radius change per unit of height
    cone_mat: np.ndarray  # (C,)
    polys: Polygons  # non-convex polygons
    poly_vertices: list = field(default_factory=list)  # their (m, 3) vertex arrays (bounds)
    poly_mat: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    # True: the triangles are float64 user geometry (Möller-Trumbore from the float64 ray), for
    # scenes whose smallest objects float32 cannot resolve (tracer/world.py); False: Embree's
    # float32 triangles, refined in float64 on their plane
    tri_float64: bool = False

    @property
    def n_triangles(self) -> int:
        return len(self.tri_ng)

    @property
    def n_spheres(self) -> int:
        return len(self.sph_radius)

    @property
    def n_cones(self) -> int:
        return len(self.cone_height)

    @property
    def n_analytic(self) -> int:
        """A: spheres, cones and non-convex polygons (the ids before the triangles')."""
        return self.n_spheres + self.n_cones + len(self.polys.edge_count)


@dataclass
class Hits:
    """Nearest hit of each ray: t (n,), kind (n,) int8 (MISS where none), idx (n,) index within
    its kind, u, v (n,) barycentrics of triangle hits."""

    t: np.ndarray
    kind: np.ndarray
    idx: np.ndarray
    u: np.ndarray
    v: np.ndarray


@dataclass
class Counters:
    """Work done by one hits stage, added up across calls (plain ints and floats)."""

    embree_rays: int = 0  # rays queried (closest, occluded, and the fused shading's shadow rays)
    embree_s: float = 0.0  # seconds inside the kernel's calls
    prim_tests: int = 0  # exact tests of analytic primitives Embree's traversal asked for

    def as_dict(self) -> dict:
        return dict(self.__dict__)


class HitsStage(Protocol):
    """Closest hit and occlusion for batches of unit rays o + t·d, t > 0 (float64, (n, 3)).

    origin (n,) int: the primitive id each ray leaves (module docstring); outward (n,) bool or
    None: whether it leaves that primitive's outer side (then that primitive is not tested)."""

    prims: Primitives
    counters: Counters
    record: list | None  # when a list, every query's rays are appended to it (benchmarks)

    def closest(
        self, o: np.ndarray, d: np.ndarray, origin: np.ndarray, outward: np.ndarray | None = None
    ) -> Hits: ...

    def occluded(
        self,
        o: np.ndarray,
        d: np.ndarray,
        dist: np.ndarray,
        origin: np.ndarray,
        outward: np.ndarray | None = None,
    ) -> np.ndarray:
        """True where any surface lies on o + t·d for 0 < t < dist (shadow rays)."""
        ...

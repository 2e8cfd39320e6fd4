"""Meshes: gmsh triangulation of a :class:`~fem_core.domain.Domain2D`, cached on disk.

The mesher is gmsh (Geuzaine & Remacle 2009, doi:10.1002/nme.2579) through its Python API. The
result is a :class:`skfem.MeshTri` whose named boundaries (``mesh.boundaries[tag]``, arrays of
facet indices) follow the domain's segment tags. Meshes are cached as ``.npz`` files named by a
hash of the domain, the mesh options and the gmsh version. A :class:`SizeField` (element sizes
given at the vertices of an earlier mesh, e.g. from an error indicator, see
:mod:`fem_core.adapt`) replaces the refinement near tagged boundaries by a gmsh background mesh.
A structured channel mesh (:func:`channel_mesh`) serves the verification tests without gmsh.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from skfem import MeshTri

from fem_core.domain import INTERNAL, Domain2D

#: Bump when the cache file layout changes.
_CACHE_FORMAT = 1
#: Default cache folder (overridden by $SHAFTROM_MESH_CACHE or a cache_dir argument).
_DEFAULT_CACHE = Path("~/.cache/shaftrom/meshes")


@dataclass(frozen=True)
class MeshOptions:
    """How a domain is meshed.

    Parameters
    ----------
    size_m : float
        Target element size far from the refined boundaries (m).
    refine_factor : float
        Element size near the refined boundaries is ``size_m / refine_factor`` (-), >= 1.
    refine_distance_m : float
        Distance over which the size grows back to ``size_m`` (m).
    """

    size_m: float = 0.05
    refine_factor: float = 3.0
    refine_distance_m: float = 0.15

    def __post_init__(self) -> None:
        if not self.size_m > 0.0:
            raise ValueError(f"size_m must be positive, got {self.size_m}")
        if not self.refine_factor >= 1.0:
            raise ValueError(f"refine_factor must be >= 1, got {self.refine_factor}")
        if not self.refine_distance_m > 0.0:
            raise ValueError(f"refine_distance_m must be positive, got {self.refine_distance_m}")


@dataclass(frozen=True, eq=False)
class SizeField:
    """Target element sizes given on a background triangulation (linear between vertices).

    gmsh meshes the domain with edge lengths following the field (its ``PostView`` background
    mesh); where the background does not cover a point the largest size applies.

    Parameters
    ----------
    points : ndarray, shape (2, n)
        Background vertices (m).
    triangles : ndarray, shape (3, m)
        Background triangles (vertex indices).
    sizes_m : ndarray, shape (n,)
        Target edge length at each vertex (m), positive.
    min_size_m, max_size_m : float
        Bounds on the size anywhere (m), ``0 < min <= max``.
    """

    points: np.ndarray
    triangles: np.ndarray
    sizes_m: np.ndarray
    min_size_m: float
    max_size_m: float

    def __post_init__(self) -> None:
        p, t, s = np.asarray(self.points), np.asarray(self.triangles), np.asarray(self.sizes_m)
        if p.ndim != 2 or p.shape[0] != 2 or t.ndim != 2 or t.shape[0] != 3:
            raise ValueError("SizeField needs points of shape (2, n) and triangles of shape (3, m)")
        if s.shape != (p.shape[1],):
            raise ValueError(f"SizeField needs one size per point, got {s.shape} for {p.shape[1]}")
        if t.size and (t.min() < 0 or t.max() >= p.shape[1]):
            raise ValueError("SizeField triangles refer to points that do not exist")
        if not np.all(np.isfinite(s)) or not np.all(s > 0.0):
            raise ValueError("SizeField sizes must be finite and positive")
        if not 0.0 < self.min_size_m <= self.max_size_m:
            raise ValueError(
                f"need 0 < min_size_m <= max_size_m, got {self.min_size_m}, {self.max_size_m}"
            )

    def digest(self) -> str:
        """SHA-256 hex digest of the field (for the mesh cache)."""
        h = hashlib.sha256()
        for a in (self.points, self.triangles, self.sizes_m):
            arr = np.ascontiguousarray(a, dtype=np.float64)
            h.update(str(arr.shape).encode())
            h.update(arr.tobytes())
        h.update(f"{self.min_size_m!r}|{self.max_size_m!r}".encode())
        return h.hexdigest()


def default_cache_dir() -> Path:
    """The mesh cache folder: ``$SHAFTROM_MESH_CACHE`` or ``~/.cache/shaftrom/meshes``."""
    env = os.environ.get("SHAFTROM_MESH_CACHE")
    return Path(env).expanduser() if env else _DEFAULT_CACHE.expanduser()


def mesh_key(domain: Domain2D, options: MeshOptions, size_field: SizeField | None = None) -> str:
    """The cache key of a (domain, options[, size field]) set: a SHA-256 hex digest."""
    import gmsh

    text = f"{_CACHE_FORMAT}|{gmsh.__version__}|{domain.digest()}|{sorted(asdict(options).items())}"
    if size_field is not None:
        text += f"|size_field={size_field.digest()}"
    return hashlib.sha256(text.encode()).hexdigest()


def build_mesh(
    domain: Domain2D,
    options: MeshOptions | None = None,
    cache_dir: Path | str | None = None,
    use_cache: bool = True,
    size_field: SizeField | None = None,
) -> MeshTri:
    """Triangulate a domain with gmsh, or load the cached triangulation.

    Parameters
    ----------
    domain : Domain2D
        What to mesh.
    options : MeshOptions, optional
        Element sizes; defaults to ``MeshOptions()``.
    cache_dir : path, optional
        Cache folder; defaults to :func:`default_cache_dir`.
    use_cache : bool
        Read and write the cache (default ``True``).
    size_field : SizeField, optional
        Element sizes from a background mesh (solution-adaptive meshing); when given it
        replaces ``options`` (which then only enter the cache key).

    Returns
    -------
    skfem.MeshTri
        Linear triangles with ``mesh.boundaries`` holding one facet-index array per tag.
    """
    options = options or MeshOptions()
    folder = Path(cache_dir).expanduser() if cache_dir is not None else default_cache_dir()
    path = folder / f"{mesh_key(domain, options, size_field)}.npz"
    if use_cache and path.exists():
        return _load(path)
    points, triangles, edges = _gmsh_triangulate(domain, options, size_field)
    mesh = _to_skfem(points, triangles, edges)
    if use_cache:
        folder.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")
        np.savez(
            tmp,
            points=points,
            triangles=triangles,
            **{f"edges__{tag}": e for tag, e in edges.items()},
        )
        tmp.replace(path)  # atomic: concurrent writers cannot leave a half-written cache file
    return mesh


def _load(path: Path) -> MeshTri:
    with np.load(path) as data:
        edges = {k.split("__", 1)[1]: data[k] for k in data.files if k.startswith("edges__")}
        return _to_skfem(data["points"], data["triangles"], edges)


def _to_skfem(points: np.ndarray, triangles: np.ndarray, edges: dict[str, np.ndarray]) -> MeshTri:
    """Build a MeshTri with boundaries from node-pair edge lists (2, n) per tag."""
    mesh = MeshTri(np.ascontiguousarray(points.T), np.ascontiguousarray(triangles.T))
    facets = np.sort(mesh.facets, axis=0)
    lookup = {(int(a), int(b)): i for i, (a, b) in enumerate(facets.T)}
    boundaries = {}
    for tag, pairs in edges.items():
        pairs = np.sort(np.asarray(pairs).reshape(2, -1), axis=0)
        boundaries[tag] = np.array([lookup[(int(a), int(b))] for a, b in pairs.T], dtype=np.int64)
    return mesh.with_boundaries(boundaries)


def _gmsh_triangulate(
    domain: Domain2D, options: MeshOptions, size_field: SizeField | None = None
) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """Run gmsh; return points (n, 2), triangles (m, 3) and per-tag edges (2, k)."""
    import gmsh

    owns = not gmsh.isInitialized()
    if owns:
        gmsh.initialize(interruptible=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add("domain")
        geo = gmsh.model.geo
        h = options.size_m
        curves_by_tag: dict[str, list[int]] = {}

        pts = [geo.addPoint(x, z, 0.0, h) for x, z in domain.vertices]
        n = len(pts)
        outer = []
        for i in range(n):
            line = geo.addLine(pts[i], pts[(i + 1) % n])
            outer.append(line)
            curves_by_tag.setdefault(domain.segment_tags[i], []).append(line)
        loops = [geo.addCurveLoop(outer)]

        for c in domain.circles:
            centre = geo.addPoint(c.x_m, c.z_m, 0.0, h)
            ring = [
                geo.addPoint(c.x_m + c.radius_m * np.cos(a), c.z_m + c.radius_m * np.sin(a), 0.0, h)
                for a in (0.0, 0.5 * np.pi, np.pi, 1.5 * np.pi)
            ]
            arcs = [geo.addCircleArc(ring[k], centre, ring[(k + 1) % 4]) for k in range(4)]
            curves_by_tag.setdefault(INTERNAL, []).extend(arcs)
            loops.append(geo.addCurveLoop(arcs))
        for poly in domain.polygons:
            ppts = [geo.addPoint(x, z, 0.0, h) for x, z in poly.vertices]
            m = len(ppts)
            lines = [geo.addLine(ppts[k], ppts[(k + 1) % m]) for k in range(m)]
            curves_by_tag.setdefault(INTERNAL, []).extend(lines)
            loops.append(geo.addCurveLoop(lines))

        surface = geo.addPlaneSurface(loops)
        geo.synchronize()
        for tag, curves in curves_by_tag.items():
            gmsh.model.addPhysicalGroup(1, curves, name=tag)
        gmsh.model.addPhysicalGroup(2, [surface], name="domain")

        refine = [c for t in domain.refine_tags for c in curves_by_tag.get(t, [])]
        if size_field is not None:
            _background_view(size_field)
        elif refine and options.refine_factor > 1.0:
            field = gmsh.model.mesh.field
            dist = field.add("Distance")
            field.setNumbers(dist, "CurvesList", refine)
            field.setNumber(dist, "Sampling", 200)  # points per curve for the distance query
            thr = field.add("Threshold")
            field.setNumber(thr, "InField", dist)
            field.setNumber(thr, "SizeMin", h / options.refine_factor)
            field.setNumber(thr, "SizeMax", h)
            field.setNumber(thr, "DistMin", 0.0)
            field.setNumber(thr, "DistMax", options.refine_distance_m)
            field.setAsBackgroundMesh(thr)
            gmsh.option.setNumber("Mesh.MeshSizeExtendFromBoundary", 0)
            gmsh.option.setNumber("Mesh.MeshSizeFromPoints", 0)
        gmsh.option.setNumber("Mesh.MeshSizeFromCurvature", 0)
        gmsh.option.setNumber("Mesh.Algorithm", 6)  # Frontal-Delaunay: good-quality triangles
        gmsh.model.mesh.generate(2)

        node_tags, coords, _ = gmsh.model.mesh.getNodes()
        index = np.full(int(node_tags.max()) + 1, -1, dtype=np.int64)
        index[node_tags.astype(np.int64)] = np.arange(node_tags.size)
        points = coords.reshape(-1, 3)[:, :2].copy()

        tri_nodes = gmsh.model.mesh.getElementsByType(2, surface)[1]  # type 2: 3-node triangle
        triangles = index[tri_nodes.astype(np.int64)].reshape(-1, 3)

        edges = {}
        for tag, curves in curves_by_tag.items():
            chunks = [gmsh.model.mesh.getElementsByType(1, c)[1] for c in curves]  # 2-node line
            nodes = np.concatenate(chunks).astype(np.int64)
            edges[tag] = index[nodes].reshape(-1, 2).T.copy()
    finally:
        if gmsh.isInitialized():
            if size_field is not None:
                # options outlive the model in a shared gmsh session: restore the defaults
                for view in gmsh.view.getTags():
                    gmsh.view.remove(view)
                gmsh.option.setNumber("Mesh.MeshSizeMin", 0.0)
                gmsh.option.setNumber("Mesh.MeshSizeMax", 1e22)
            gmsh.model.remove()
        if owns:
            gmsh.finalize()

    # gmsh keeps geometry-only nodes (circle centres) that no triangle uses: drop them.
    used = np.unique(triangles)
    remap = np.full(points.shape[0], -1, dtype=np.int64)
    remap[used] = np.arange(used.size)
    return points[used], remap[triangles], {k: remap[v] for k, v in edges.items()}


def _background_view(size_field: SizeField) -> None:
    """Make ``size_field`` gmsh's background mesh (a list-based scalar-triangle view)."""
    import gmsh

    p = np.asarray(size_field.points, dtype=float)
    t = np.asarray(size_field.triangles, dtype=np.int64)
    s = np.asarray(size_field.sizes_m, dtype=float)
    # "ST" list data per triangle: x1 x2 x3, y1 y2 y3, z1 z2 z3, then the three values.
    data = np.concatenate([p[0][t].T, p[1][t].T, np.zeros((t.shape[1], 3)), s[t].T], axis=1)
    view = gmsh.view.add("size_field")
    gmsh.view.addListData(view, "ST", t.shape[1], data.ravel().tolist())
    field = gmsh.model.mesh.field
    post = field.add("PostView")
    field.setNumber(post, "ViewTag", view)
    field.setAsBackgroundMesh(post)
    gmsh.option.setNumber("Mesh.MeshSizeExtendFromBoundary", 0)
    gmsh.option.setNumber("Mesh.MeshSizeFromPoints", 0)
    gmsh.option.setNumber("Mesh.MeshSizeMin", size_field.min_size_m)
    gmsh.option.setNumber("Mesh.MeshSizeMax", size_field.max_size_m)


def channel_mesh(length_m: float, width_m: float, nx: int, ny: int) -> MeshTri:
    """A structured triangulation of the channel ``[0, length] x [-width/2, width/2]``.

    Boundaries: ``inlet`` (x = 0), ``outlet`` (x = length), ``wall`` (both long sides).

    Parameters
    ----------
    length_m, width_m : float
        Channel size (m).
    nx, ny : int
        Cells along and across the channel (each cell is split into two triangles).
    """
    mesh = MeshTri.init_tensor(
        np.linspace(0.0, length_m, nx + 1), np.linspace(-0.5 * width_m, 0.5 * width_m, ny + 1)
    )
    tol = 1e-9 * max(length_m, width_m)  # midpoint test tolerance, relative to the size
    return mesh.with_boundaries(
        {
            "inlet": lambda x: np.abs(x[0]) < tol,
            "outlet": lambda x: np.abs(x[0] - length_m) < tol,
            "wall": lambda x: np.abs(np.abs(x[1]) - 0.5 * width_m) < tol,
        }
    )

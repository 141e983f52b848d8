"""Scene pipeline: TOML/mesh -> float scene -> quantised integer scene with paired slots.

This is the first box of the data flow (paper Figure 1, "scene set up"). Everything the
hardware sees is an integer produced here:

* vertices and the eye ``P`` as signed integers of ``coord_bits`` over the scene's bounds
  (one uniform scale, so the geometry is not distorted);
* ray directions ``D(x, y) = (D0 + x*DU + y*DV) >> F`` with integer ``D0, DU, DV``: the ray
  generator needs adders only, and the ``F`` guard bits keep the accumulated step error
  below half a unit of ``D`` (``F`` = ceil(log2(max(W, H))) + 1);
* slots of four vertices ``(A, B, C, D)`` holding triangles ``(A, B, C)`` and ``(C, B, D)``
  that share the edge ``BC`` (paper section II-C), found by a maximum matching on the
  mesh's dual graph. Unpaired triangles take a slot alone.

The camera convention is the project's (``shared/DESIGN.md``): forward
``f = normalize(target - eye)``, right ``r = normalize(f x up)``, ``u = r x f``; pixel
``(x, y)`` counts from the top left and its ray goes through the pixel centre.
"""

import math
import os
import tomllib
from dataclasses import dataclass, field
from importlib import resources

import numpy as np

from .errors import CremaError

__all__ = [
    "Camera", "FloatScene", "QuantisedScene", "Quantisation", "RayBasis",
    "load_scene", "default_scene_path", "quantise", "pair_triangles", "camera_basis",
    "float_ray_directions", "MIN_BITS", "MAX_COORD_BITS", "MAX_DIR_BITS",
]

#: Smallest precision accepted for coordinates and directions.
MIN_BITS = 4
#: Largest coordinate precision: keeps every ROM field in one 32-bit word and the
#: golden model's per-ray values (edge volumes, denominators) inside int64.
MAX_COORD_BITS = 18
#: Largest direction precision (the ray generator's D0/DU/DV plus guard bits fit 32 bits).
MAX_DIR_BITS = 18


def default_scene_path():
    """Path of the embedded default scene (a 48-triangle torus)."""
    return str(resources.files("crema_hw").joinpath("scenes", "default.toml"))


@dataclass(frozen=True)
class Camera:
    """A pinhole camera in the project's convention (vertical ``fov`` in degrees)."""
    eye: tuple
    target: tuple
    up: tuple
    fov: float
    width: int
    height: int
    box: tuple = None  # optional ((x0,y0,z0),(x1,y1,z1)) the eye may move in

    def __post_init__(self):
        if not (isinstance(self.width, int) and isinstance(self.height, int)):
            raise CremaError("camera width and height must be integers")
        if not (1 <= self.width <= 4096 and 1 <= self.height <= 4096):
            raise CremaError(f"camera size {self.width}x{self.height} out of range 1..4096")
        if not (0.0 < self.fov < 179.0):
            raise CremaError(f"camera fov {self.fov} must lie between 0 and 179 degrees")
        vals = np.array([*self.eye, *self.target, *self.up], dtype=float)
        if vals.shape != (9,) or not np.all(np.isfinite(vals)):
            raise CremaError("camera eye, target and up must be three finite numbers each")
        f = np.subtract(self.target, self.eye)
        if np.linalg.norm(f) == 0:
            raise CremaError("camera eye and target coincide")
        if np.linalg.norm(np.cross(f, self.up)) < 1e-9 * np.linalg.norm(f) * np.linalg.norm(self.up):
            raise CremaError("camera up is parallel to the view direction")

    def with_size(self, width, height):
        return Camera(self.eye, self.target, self.up, self.fov, width, height, self.box)


def camera_basis(camera):
    """Return ``(f, r, u)``: forward, right and up unit vectors of the convention."""
    f = np.asarray(camera.target, float) - np.asarray(camera.eye, float)
    f /= np.linalg.norm(f)
    r = np.cross(f, np.asarray(camera.up, float))
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    return f, r, u


def _pixel_affine(camera):
    """Float ``(d0, du, dv)`` with ``d(x, y) = d0 + x*du + y*dv`` (pixel-centre rays)."""
    f, r, u = camera_basis(camera)
    w, h = camera.width, camera.height
    th = math.tan(math.radians(camera.fov) / 2.0)
    aspect = w / h
    d0 = f + (1.0 / w - 1.0) * th * aspect * r + (1.0 - 1.0 / h) * th * u
    du = (2.0 * th * aspect / w) * r
    dv = (-2.0 * th / h) * u
    return d0, du, dv


def float_ray_directions(camera):
    """Float64 ray directions, shape ``(H*W, 3)``, row-major from the top-left pixel."""
    d0, du, dv = _pixel_affine(camera)
    ys, xs = np.mgrid[0:camera.height, 0:camera.width]
    d = d0[None, :] + xs.reshape(-1, 1) * du[None, :] + ys.reshape(-1, 1) * dv[None, :]
    return d


@dataclass
class FloatScene:
    """The scene as the user described it, in float64 scene units."""
    vertices: np.ndarray          # (nv, 3) float64
    faces: np.ndarray             # (nf, 3) int64, face index = triangle id
    camera: Camera
    light_dir: np.ndarray = None  # unit vector toward the light, or None
    light_pos: np.ndarray = None
    shading: str = "diffuse"
    ambient: float = 0.18
    face_colors: np.ndarray = None  # (nf, 3) uint8
    background: tuple = (20, 24, 48)
    coord_bits: int = 12
    dir_bits: int = 12
    source: str = "<memory>"

    @property
    def triangles(self):
        """(nf, 3, 3) float64 triangle corners."""
        return self.vertices[self.faces]


@dataclass(frozen=True)
class RayBasis:
    """Integer ray generator parameters: ``D(x, y) = (D0 + x*DU + y*DV) >> frac_bits``."""
    d0: tuple
    du: tuple
    dv: tuple
    frac_bits: int
    width: int
    height: int

    def corners(self):
        """The four corner rays (integers); every component's extremes lie among them."""
        out = []
        for x in (0, self.width - 1):
            for y in (0, self.height - 1):
                out.append(tuple((self.d0[i] + x * self.du[i] + y * self.dv[i]) >> self.frac_bits
                                 for i in range(3)))
        return out


@dataclass(frozen=True)
class Quantisation:
    """The affine map from scene units to the integer grid, and its error bounds."""
    center: tuple
    scale: float        # integer units per scene unit
    coord_bits: int
    dir_bits: int
    dir_scale: float    # integer direction units per unit of the float pixel ray d

    @property
    def vertex_error(self):
        """Largest Euclidean distance (scene units) between a vertex and its quantised copy."""
        return math.sqrt(3) * 0.5 / self.scale

    def to_grid(self, points):
        return np.rint((np.asarray(points, float) - np.asarray(self.center)) * self.scale)

    def to_scene(self, q):
        return np.asarray(q, float) / self.scale + np.asarray(self.center)


@dataclass
class QuantisedScene:
    """Everything the hardware holds for one scene: slots, eye, ray basis, shading data.

    Members
    -------
    slots : (S, 4, 3) int64
        Vertices ``A, B, C, D`` of each slot in grid units.
    slot_ids : (S, 2) int64
        Triangle ids (mesh face indices) of ``(A, B, C)`` and ``(C, B, D)``; -1 = empty.
    eye : (3,) int64
        The ray origin ``P`` on the grid.
    rays : RayBasis
        The ray generator's integer parameters.
    colors : (T, 2, 3) uint8
        Per triangle id: lit colour when the ray meets the slot normal head-on (b < 0)
        and from behind (b > 0).
    """
    slots: np.ndarray
    slot_ids: np.ndarray
    eye: np.ndarray
    rays: RayBasis
    quant: Quantisation
    colors: np.ndarray
    background: tuple
    shading: str
    depth_params: tuple        # (M, O, g): code = clamp(((a*M)//b - O) >> g, 0, 255)
    n_triangles: int           # faces in the mesh (ids run 0..n_triangles-1)
    n_used: int                # triangles placed in slots
    dropped: int               # degenerate triangles dropped
    float_scene: FloatScene = field(repr=False, default=None)
    eye_box: tuple = None      # grid-unit box the eye may move in, or None

    @property
    def n_slots(self):
        return int(self.slots.shape[0])

    @property
    def n_pairs(self):
        return int(np.count_nonzero(self.slot_ids[:, 1] >= 0))

    @property
    def pairing_ratio(self):
        """Share of placed triangles that sit in a pair (1.0 = perfect matching)."""
        return 0.0 if self.n_used == 0 else 2 * self.n_pairs / self.n_used

    @property
    def width(self):
        return self.rays.width

    @property
    def height(self):
        return self.rays.height

    @property
    def id_bits(self):
        """Unsigned bits for a triangle id, plus one code for "no triangle"."""
        return max(1, int(self.n_triangles).bit_length())

    def summary(self):
        return (f"{self.n_triangles} triangles ({self.dropped} degenerate dropped), "
                f"{self.n_slots} slots, {self.n_pairs} pairs, pairing ratio "
                f"{self.pairing_ratio:.3f}, coord_bits {self.quant.coord_bits}, "
                f"dir_bits {self.quant.dir_bits}, vertex error <= {self.quant.vertex_error:.3g}")


# --------------------------------------------------------------------------- loading

def _vec3(value, what, source):
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise CremaError(f"{source}: {what} must be three numbers") from None
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise CremaError(f"{source}: {what} must be three finite numbers")
    return arr


def _transform_matrix(spec, source):
    if spec is None:
        return np.eye(4)
    if isinstance(spec, list):
        m = np.asarray(spec, dtype=float)
        if m.shape != (4, 4) or not np.all(np.isfinite(m)):
            raise CremaError(f"{source}: mesh.transform must be a 4x4 matrix or a table")
        return m
    if not isinstance(spec, dict):
        raise CremaError(f"{source}: mesh.transform must be a 4x4 matrix or a table")
    unknown = set(spec) - {"rotate", "scale", "translate"}
    if unknown:
        raise CremaError(f"{source}: unknown mesh.transform keys {sorted(unknown)}")
    rx, ry, rz = np.radians(_vec3(spec.get("rotate", [0, 0, 0]), "transform.rotate", source))
    s = spec.get("scale", 1.0)
    s = np.full(3, float(s)) if np.isscalar(s) else _vec3(s, "transform.scale", source)
    t = _vec3(spec.get("translate", [0, 0, 0]), "transform.translate", source)

    def rot(axis, a):
        c, si = math.cos(a), math.sin(a)
        m = np.eye(3)
        i, j = [(1, 2), (0, 2), (0, 1)][axis]
        m[i, i], m[i, j], m[j, i], m[j, j] = c, -si, si, c
        if axis == 1:
            m[i, j], m[j, i] = si, -si
        return m

    r = rot(2, rz) @ rot(1, ry) @ rot(0, rx)
    out = np.eye(4)
    out[:3, :3] = r @ np.diag(s)
    out[:3, 3] = t
    return out


def _load_mesh(path, source):
    import trimesh
    if not os.path.exists(path):
        raise CremaError(f"{source}: mesh file {path!r} not found")
    if os.path.isdir(path):
        raise CremaError(f"{source}: mesh path {path!r} is a directory")
    try:
        mesh = trimesh.load(path, process=False, force="mesh")
    except Exception as exc:  # trimesh raises many types for unreadable files
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise CremaError(f"{path}: not a mesh trimesh can read ({msg})") from None
    if not isinstance(mesh, trimesh.Trimesh):
        raise CremaError(f"{path}: not a triangle mesh")
    vertices = np.asarray(mesh.vertices, dtype=float)
    faces = np.asarray(mesh.faces, dtype=np.int64).reshape(-1, 3)
    if len(faces) == 0 or len(vertices) == 0:
        raise CremaError(f"{path}: mesh is empty (no triangles)")
    if not np.all(np.isfinite(vertices)):
        raise CremaError(f"{path}: mesh has non-finite vertex coordinates")
    colors = None
    try:
        if mesh.visual.kind == "face":
            colors = np.asarray(mesh.visual.face_colors)[:, :3].astype(np.uint8)
    except Exception:
        colors = None
    return vertices, faces, colors


def _framing_camera(vertices, width=256, height=128, fov=40.0):
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    center = (lo + hi) / 2
    radius = max(float(np.linalg.norm(vertices - center, axis=1).max()), 1e-9)
    direction = np.array([0.55, -0.8, 0.5])
    direction /= np.linalg.norm(direction)
    dist = radius / math.sin(math.radians(fov) / 2) * 1.02
    eye = center + direction * dist
    extent = hi - lo
    up = np.zeros(3)
    up[int(np.argmin(extent)) if extent.min() < 0.5 * extent.max() else 2] = 1.0
    if np.linalg.norm(np.cross(center - eye, up)) < 1e-6 * dist:
        up = np.array([0.0, 1.0, 0.0])
    return Camera(tuple(eye), tuple(center), tuple(up), fov, width, height)


def load_scene(path=None, *, width=None, height=None, coord_bits=None, dir_bits=None):
    """Load a scene TOML (or a bare mesh file) into a :class:`FloatScene`.

    ``path=None`` loads the embedded default scene. ``width``/``height``/``coord_bits``/
    ``dir_bits`` override what the file says.
    """
    path = default_scene_path() if path is None else os.fspath(path)
    if not os.path.exists(path):
        raise CremaError(f"scene file {path!r} not found")
    source = os.path.basename(path)
    if path.lower().endswith(".toml"):
        try:
            with open(path, "rb") as f:
                doc = tomllib.load(f)
        except tomllib.TOMLDecodeError as exc:
            raise CremaError(f"{source}: not valid TOML ({exc})") from None
        unknown = set(doc) - {"mesh", "camera", "light", "materials", "precision", "shading"}
        if unknown:
            raise CremaError(f"{source}: unknown sections {sorted(unknown)}")
        mesh_doc = doc.get("mesh")
        if not isinstance(mesh_doc, dict) or "path" not in mesh_doc:
            raise CremaError(f"{source}: [mesh] path is required")
        mesh_path = os.path.join(os.path.dirname(os.path.abspath(path)), mesh_doc["path"])
        vertices, faces, colors = _load_mesh(mesh_path, source)
        m = _transform_matrix(mesh_doc.get("transform"), source)
        vertices = vertices @ m[:3, :3].T + m[:3, 3]
        if not np.all(np.isfinite(vertices)):
            raise CremaError(f"{source}: transformed mesh has non-finite coordinates")
        cam_doc = doc.get("camera")
        if cam_doc is None:
            camera = _framing_camera(vertices)
        else:
            try:
                box = cam_doc.get("box")
                if box is not None:
                    box = (tuple(_vec3(box[0], "camera.box[0]", source)),
                           tuple(_vec3(box[1], "camera.box[1]", source)))
                camera = Camera(
                    tuple(_vec3(cam_doc["eye"], "camera.eye", source)),
                    tuple(_vec3(cam_doc["target"], "camera.target", source)),
                    tuple(_vec3(cam_doc.get("up", [0, 0, 1]), "camera.up", source)),
                    float(cam_doc.get("fov", 40.0)),
                    int(cam_doc.get("width", 256)), int(cam_doc.get("height", 128)), box)
            except KeyError as exc:
                raise CremaError(f"{source}: [camera] needs {exc.args[0]!r}") from None
            except CremaError as exc:
                raise CremaError(f"{source}: {exc}") from None
        light = doc.get("light", {})
        light_dir = light_pos = None
        if "position" in light:
            light_pos = _vec3(light["position"], "light.position", source)
        elif "direction" in light:
            light_dir = _vec3(light["direction"], "light.direction", source)
            if np.linalg.norm(light_dir) == 0:
                raise CremaError(f"{source}: light.direction is zero")
            light_dir = light_dir / np.linalg.norm(light_dir)
        shading_doc = doc.get("shading", {})
        shading = shading_doc.get("mode", "diffuse" if light else "depth")
        if shading not in ("diffuse", "depth"):
            raise CremaError(f"{source}: shading.mode must be 'diffuse' or 'depth'")
        ambient = float(shading_doc.get("ambient", 0.18))
        mat = doc.get("materials", {})
        nf = len(faces)
        if colors is None:
            palette = np.asarray(mat.get("palette", [mat.get("color", [200, 200, 200])]))
            if palette.ndim != 2 or palette.shape[1] != 3 or len(palette) == 0:
                raise CremaError(f"{source}: materials.palette must be a list of [r, g, b]")
            colors = palette[np.arange(nf) % len(palette)]
        colors = np.clip(np.asarray(colors), 0, 255).astype(np.uint8)
        background = tuple(int(c) for c in mat.get("background", (20, 24, 48)))
        prec = doc.get("precision", {})
        cb = int(prec.get("coord_bits", 12))
        db = int(prec.get("dir_bits", 12))
    else:
        vertices, faces, colors = _load_mesh(path, source)
        camera = _framing_camera(vertices)
        light_dir = np.array([-0.4, -0.6, 1.0]) / np.linalg.norm([-0.4, -0.6, 1.0])
        light_pos = None
        shading, ambient, background = "diffuse", 0.18, (20, 24, 48)
        if colors is None:
            colors = np.full((len(faces), 3), 200, np.uint8)
        cb, db = 12, 12
    if width is not None or height is not None:
        camera = camera.with_size(width or camera.width, height or camera.height)
    cb = coord_bits if coord_bits is not None else cb
    db = dir_bits if dir_bits is not None else db
    if not (MIN_BITS <= cb <= MAX_COORD_BITS):
        raise CremaError(f"coord_bits {cb} unsupported: choose {MIN_BITS}..{MAX_COORD_BITS}")
    if not (MIN_BITS <= db <= MAX_DIR_BITS):
        raise CremaError(f"dir_bits {db} unsupported: choose {MIN_BITS}..{MAX_DIR_BITS}")
    return FloatScene(vertices, faces, camera, light_dir, light_pos, shading, ambient,
                      colors, background, cb, db, source)


# --------------------------------------------------------------------------- pairing

def pair_triangles(faces):
    """Pair edge-sharing triangles by a maximum matching on the dual graph.

    Returns a list of slots, each ``((ia, ib, ic, id), (t1, t2))``: vertex indices of
    ``A, B, C, D`` and the two face ids (``t2 = -1`` for a lone triangle, then ``D = C``).
    Triangle 1 keeps its winding as ``(A, B, C)``; triangle 2 is stored as ``(C, B, D)``.
    """
    import networkx as nx
    faces = np.asarray(faces)
    edge_faces = {}
    for fi, (a, b, c) in enumerate(faces.tolist()):
        for u, v in ((a, b), (b, c), (c, a)):
            edge_faces.setdefault((min(u, v), max(u, v)), []).append(fi)
    graph = nx.Graph()
    graph.add_nodes_from(range(len(faces)))
    for fs in edge_faces.values():
        for i in range(len(fs)):
            for j in range(i + 1, len(fs)):
                if fs[i] != fs[j]:
                    graph.add_edge(fs[i], fs[j])
    matching = nx.max_weight_matching(graph, maxcardinality=True)
    partner = {}
    for u, v in matching:
        partner[u], partner[v] = v, u
    slots = []
    for fi in range(len(faces)):
        if fi in partner and partner[fi] < fi:
            continue
        f1 = faces[fi].tolist()
        if fi not in partner:
            a, b, c = f1
            slots.append(((a, b, c, c), (fi, -1)))
            continue
        fj = partner[fi]
        f2 = set(faces[fj].tolist())
        shared = [v for v in f1 if v in f2]
        # rotate triangle 1 so that the shared edge is (B, C)
        for k in range(3):
            a, b, c = f1[k], f1[(k + 1) % 3], f1[(k + 2) % 3]
            if b in shared and c in shared:
                break
        (d,) = [v for v in faces[fj].tolist() if v not in (b, c)] or [c]
        slots.append(((a, b, c, d), (fi, fj)))
    return slots


# --------------------------------------------------------------------------- quantise

def _bounds_points(scene):
    pts = [scene.vertices, np.asarray(scene.camera.eye)[None, :]]
    if scene.camera.box is not None:
        pts.append(np.asarray(scene.camera.box))
    return np.vstack(pts)


def _quantise_directions(camera, dir_bits):
    d0, du, dv = _pixel_affine(camera)
    w, h = camera.width, camera.height
    frac = max(w, h).bit_length() + 1
    corners = np.array([d0 + x * du + y * dv for x in (0, w - 1) for y in (0, h - 1)])
    limit = (1 << (dir_bits - 1)) - 1
    k = limit / np.abs(corners).max()
    for _ in range(64):
        one = 1 << frac
        D0 = [int(round(v * k * one)) + (one >> 1) for v in d0]
        DU = [int(round(v * k * one)) for v in du]
        DV = [int(round(v * k * one)) for v in dv]
        basis = RayBasis(tuple(D0), tuple(DU), tuple(DV), frac, w, h)
        if max(abs(c) for cr in basis.corners() for c in cr) <= limit:
            return basis, k
        k *= 0.999
    raise AssertionError("direction quantisation did not converge")


def _lit_colors(scene, tri_float, normals):
    """(T, 2, 3) colours: index 0 seen against the slot normal (b<0), 1 from behind."""
    nf = len(scene.faces)
    out = np.zeros((nf, 2, 3), np.uint8)
    base = scene.face_colors.astype(float)
    if scene.shading == "depth":
        out[:] = 255
        return out
    for side, sign in ((0, 1.0), (1, -1.0)):
        n = normals * sign
        if scene.light_pos is not None:
            l = scene.light_pos[None, :] - tri_float.mean(axis=1)
            l /= np.maximum(np.linalg.norm(l, axis=1, keepdims=True), 1e-300)
        else:
            l = np.broadcast_to(scene.light_dir if scene.light_dir is not None
                                else np.array([0.0, 0.0, 1.0]), n.shape)
        lam = np.clip((n * l).sum(axis=1), 0.0, 1.0)
        inten = scene.ambient + (1.0 - scene.ambient) * lam
        out[:, side, :] = np.clip(np.rint(base * inten[:, None]), 0, 255).astype(np.uint8)
    return out


def quantise(scene, *, n_slots=None):
    """Quantise a :class:`FloatScene` and pair its triangles into slots.

    ``n_slots`` pads the slot list with empty slots (for a capacity design); a scene that
    needs more raises :class:`CremaError` naming what would fit.
    """
    cb, db = scene.coord_bits, scene.dir_bits
    pts = _bounds_points(scene)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    center = (lo + hi) / 2
    half = float(np.max(hi - lo)) / 2
    if half == 0:
        raise CremaError(f"{scene.source}: scene has zero extent")
    scale = ((1 << (cb - 1)) - 1) / half
    rays, dir_scale = _quantise_directions(scene.camera, db)
    quant = Quantisation(tuple(center), scale, cb, db, dir_scale)
    qv = quant.to_grid(scene.vertices).astype(np.int64)
    eye = quant.to_grid(scene.camera.eye).astype(np.int64)
    eye_box = None
    if scene.camera.box is not None:
        b = quant.to_grid(np.asarray(scene.camera.box)).astype(np.int64)
        eye_box = (tuple(b.min(axis=0)), tuple(b.max(axis=0)))
    faces = scene.faces
    tri = qv[faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    ft = scene.vertices[faces]
    fn = np.linalg.norm(np.cross(ft[:, 1] - ft[:, 0], ft[:, 2] - ft[:, 0]), axis=1)
    fe = np.max([np.sum((ft[:, i] - ft[:, j]) ** 2, axis=1) for i, j in ((0, 1), (1, 2), (2, 0))],
                axis=0)
    # degenerate: zero area on the grid, or (numerically) zero area in the float mesh
    keep = np.any(n != 0, axis=1) & (fn > 1e-12 * fe)
    dropped = int(np.count_nonzero(~keep))
    if not np.any(keep):
        hint = ""
        for bits in range(cb + 1, MAX_COORD_BITS + 1):
            s2 = ((1 << (bits - 1)) - 1) / half
            t2 = np.rint((scene.vertices - center) * s2).astype(np.int64)[faces]
            if np.any(np.cross(t2[:, 1] - t2[:, 0], t2[:, 2] - t2[:, 0]) != 0):
                hint = f"; coord_bits {bits} keeps some"
                break
        raise CremaError(f"{scene.source}: every triangle is degenerate at coord_bits {cb}{hint}")
    kept_ids = np.flatnonzero(keep)
    slot_list = pair_triangles(faces[kept_ids])
    verts, ids = [], []
    for (ia, ib, ic, idd), (t1, t2) in slot_list:
        verts.append(qv[[ia, ib, ic, idd]])
        ids.append((int(kept_ids[t1]), int(kept_ids[t2]) if t2 >= 0 else -1))
    slots = np.array(verts, dtype=np.int64).reshape(-1, 4, 3)
    slot_ids = np.array(ids, dtype=np.int64).reshape(-1, 2)
    if n_slots is not None:
        if n_slots < len(slots):
            raise CremaError(f"{scene.source}: needs {len(slots)} slots, the design has {n_slots}")
        pad = n_slots - len(slots)
        slots = np.concatenate([slots, np.zeros((pad, 4, 3), np.int64)])
        slot_ids = np.concatenate([slot_ids, np.full((pad, 2), -1, np.int64)])
    # float normals in slot winding, per triangle id, for two-sided lighting
    nf = len(faces)
    normals = np.zeros((nf, 3))
    tri_float = scene.vertices[faces]
    fv = scene.vertices
    for (ia, ib, ic, idd), (t1, t2) in slot_list:
        a, b, c, d = fv[ia], fv[ib], fv[ic], fv[idd]
        normals[kept_ids[t1]] = np.cross(b - a, c - a)
        if t2 >= 0:
            normals[kept_ids[t2]] = np.cross(b - c, d - c)
    nn = np.linalg.norm(normals, axis=1, keepdims=True)
    normals = np.where(nn > 0, normals / np.where(nn > 0, nn, 1), 0)
    colors = _lit_colors(scene, tri_float, normals)
    depth_params = _depth_params(scene, quant, rays, eye)
    return QuantisedScene(slots, slot_ids, eye, rays, quant, colors, tuple(scene.background),
                          scene.shading, depth_params, nf, int(len(kept_ids)), dropped,
                          scene, eye_box)


def _depth_params(scene, quant, rays, eye):
    """Integers ``(M, O, g)`` of the depth shade ``clamp(((a*M)//b - O) >> g, 0, 255)``.

    ``t = a/b`` is the ray parameter in units of ``D``; since ``D . f`` is the same for every
    pixel, ``t`` is proportional to view depth. ``[t_near, t_far]`` covers the mesh's
    bounding sphere; ``g`` fractional bits keep the scale ``M`` exact to 1 part in 2^10.
    """
    f, _, _ = camera_basis(scene.camera)
    d0 = np.array(rays.d0, float) / (1 << rays.frac_bits)
    dz = float(np.dot(d0, f))  # grid units of view depth per unit t
    lo, hi = scene.vertices.min(axis=0), scene.vertices.max(axis=0)
    c = quant.to_grid((lo + hi) / 2)
    r = float(np.linalg.norm(hi - lo)) / 2 * quant.scale
    z = float(np.dot(c - eye, f))
    t_near, t_far = max(z - r, 0.0) / dz, max(z + r, 1e-9) / dz
    span = max(t_far - t_near, 1e-12)
    g = 0
    while 255.0 / span * (1 << g) < (1 << 10) and g < 40:
        g += 1
    m = max(1, int(round(255.0 / span * (1 << g))))
    o = int(round(t_near * m))
    return (m, o, g)

"""Place SMF's keypoints on a character by clicking on it (notebook 06).

A keypoint of a character is a set of its faces (the annotation ``animate --annotation``
reads; the keypoint is their centroids' mean). A click lands on the surface, but a joint
lies inside the limb, so `KeypointPicker` turns a click into the faces *around* the limb
there: the joint is the centre of the largest ball inside the mesh that touches the
surface at the click (`joint_under`), and the keypoint gets the faces around it
(`faces_around`: a ring about a limb, or where the joint lies off the centre of a thick
part, the ring cut through it by a plane) whose centroids' mean is the joint.
`KeypointPicker.view` shows the character with pyvista's surface point picking: each
click places the keypoint named in the panel and moves on to the next missing one;
``save`` refuses to write until all names are placed.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from smf_lite.io.meshes import InputError

RING_SECTORS = 24
"""`faces_around` cuts the surface by a plane and keeps, in each of this many angular
sectors about the point, the nearest faces: a ring that goes all round the point."""

PLANE_NORMALS = 32
"""Plane normals `faces_around` tries, spread over a hemisphere (a Fibonacci lattice)."""


def faces_around(vertices, faces, point, ring: float = 0.02) -> np.ndarray:
    """Faces around ``point`` whose centroids' mean (the keypoint) lies at the point:
    (k,) int64 indices, at least one.

    On a limb the faces whose centroids lie within ``ring`` (m) of the nearest face
    centroid's distance to ``point`` form a ring about its axis, centred on it. Where the
    point lies off the centre of a thick part (a joint low in a big head, the pelvis in a
    wide torso) those nearest faces are a patch on one side and their mean sits on the
    surface, centimetres from the joint. Then the surface is cut by planes through the
    point (the direction to that patch and :data:`PLANE_NORMALS` others): in each of
    :data:`RING_SECTORS` sectors about the point the nearest faces of the cut (within
    ``ring``), and the cut whose mean lies closest to the point is kept."""
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces)
    p = np.asarray(point, dtype=np.float64)
    C = V[F].mean(1)
    d = np.linalg.norm(C - p, axis=1)
    best = np.flatnonzero(d <= d.min() + ring).astype(np.int64)
    off = C[best].mean(0) - p
    gap = float(np.linalg.norm(off))
    if gap <= ring / 2:
        return best
    half = max(ring / 2, float(np.linalg.norm(V[F[:, 1]] - V[F[:, 0]], axis=1).mean()))
    i = np.arange(PLANE_NORMALS) + 0.5
    z = i / PLANE_NORMALS
    turn = np.pi * (1 + 5 ** 0.5) * i
    normals = np.stack([np.sqrt(1 - z ** 2) * np.cos(turn), np.sqrt(1 - z ** 2) * np.sin(turn),
                        z], axis=1)
    for n in np.vstack([off / gap, normals]):
        cut = _ring_in_plane(C - p, n, ring, half)
        if cut is not None and np.linalg.norm(C[cut].mean(0) - p) < gap:
            best, gap = cut, float(np.linalg.norm(C[cut].mean(0) - p))
    return best


def _ring_in_plane(rel, normal, ring: float, half: float):
    """Faces (centroids ``rel`` relative to the point) within ``half`` of the plane through
    the point with ``normal``, the nearest ones (within ``ring``) in each angular sector;
    None unless every sector has some (the cut does not go all round the point)."""
    h = rel @ normal
    slab = np.flatnonzero(np.abs(h) <= half)
    if slab.size == 0:
        return None
    q = rel[slab] - h[slab, None] * normal
    a = np.cross(normal, [1.0, 0.0, 0.0] if abs(normal[0]) < 0.9 else [0.0, 1.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(normal, a)
    sector = (np.floor((np.arctan2(q @ b, q @ a) + np.pi) / (2 * np.pi) * RING_SECTORS)
              .astype(np.int64) % RING_SECTORS)
    r = np.linalg.norm(q, axis=1)
    keep = []
    for s in range(RING_SECTORS):
        mine = sector == s
        if not mine.any():
            return None
        keep.append(slab[mine][r[mine] <= r[mine].min() + ring])
    return np.unique(np.concatenate(keep)).astype(np.int64)


def joint_under(vertices, faces, point, min_angle_deg: float = 30.0) -> np.ndarray:
    """The joint under a surface point: the centre of the largest ball inside the mesh that
    touches the surface there (the shrinking-ball medial point).

    With m the inward normal at ``point`` p (area-weighted over the faces within 1.5 mean
    edge lengths of it), a ball centred at p + r m
    starts large and shrinks: while a vertex q lies inside it, r becomes the radius of the
    ball through p and q centred on the normal line, |q - p|^2 / (2 m . (q - p)). A q that
    would touch the ball within ``min_angle_deg`` of p (seen from the centre) is the
    faceting of the surface near p, not its far side, and stops the shrinking. On a limb
    the centre lies on its axis, on the end of a limb (a toe, a hand) inside the end cap,
    in the torso half way through it. The balls are tested against the vertices, so edges
    should be shorter than the limbs are thick (true of scanned, sculpted and
    marching-cubes meshes; subdivide a low-poly one first).
    """
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces)
    p = np.asarray(point, dtype=np.float64)
    C = V[F].mean(1)
    N = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])      # outward, 2 x area
    edge = np.linalg.norm(V[F[:, 1]] - V[F[:, 0]], axis=1).mean()
    near = np.linalg.norm(C - p, axis=1) <= 1.5 * edge               # the faces about p
    if not near.any():
        near = np.linalg.norm(C - p, axis=1) == np.linalg.norm(C - p, axis=1).min()
    m = -N[near].sum(0)                                               # inward, area-weighted
    m /= max(np.linalg.norm(m), 1e-300)
    cos_min = np.cos(np.radians(min_angle_deg))
    r = float(np.ptp(V, axis=0).max())
    for _ in range(100):
        c = p + r * m
        d = np.linalg.norm(V - c, axis=1)
        j = int(np.argmin(d))
        if d[j] >= r * (1 - 1e-9):
            break
        q = V[j] - p
        along = float(q @ m)
        if along <= 0:
            break
        r_new = float(q @ q) / (2 * along)
        c_new = p + r_new * m
        a, b = p - c_new, V[j] - c_new
        if a @ b / max(np.linalg.norm(a) * np.linalg.norm(b), 1e-300) > cos_min:
            break  # q is next to p: the surface's own facets
        r = r_new
    return p + r * m


def ray_hits(vertices, faces, origin, direction) -> np.ndarray:
    """Distances t > 0 at which the ray origin + t direction crosses the mesh's triangles
    (Moller-Trumbore on all faces), sorted."""
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces)
    o, d = np.asarray(origin, dtype=np.float64), np.asarray(direction, dtype=np.float64)
    a, e1, e2 = V[F[:, 0]], V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]
    p = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, p)
    ok = np.abs(det) > 1e-14
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = o - a
    u = np.einsum("ij,ij->i", s, p) * inv
    q = np.cross(s, e1)
    v = (q @ d) * inv
    t = np.einsum("ij,ij->i", e2, q) * inv
    hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 1e-9)
    t = np.sort(t[hit])
    return t[np.r_[True, np.diff(t) > 1e-9]] if t.size else t  # once through an edge


def front_click(vertices, faces, point, direction=(0.0, 1.0, 0.0)) -> np.ndarray | None:
    """Where a click over ``point`` lands in a view looking along ``direction`` (default
    from the front of a body facing -y): the first surface hit of the ray through it, or
    None if the ray misses."""
    d = np.asarray(direction, dtype=np.float64)
    d = d / np.linalg.norm(d)
    V = np.asarray(vertices, dtype=np.float64)
    start = np.asarray(point, dtype=np.float64) - d * (np.ptp(V, axis=0).max() * 2)
    t = ray_hits(V, faces, start, d)
    return None if t.size == 0 else start + t[0] * d


def _inside(vertices, faces, point) -> bool:
    """Whether a point is inside a closed mesh (odd number of crossings along +x)."""
    return ray_hits(vertices, faces, point, (1.0, 0.0, 0.0)).size % 2 == 1


def automatic_joints(vertices, reference_vertices, reference_joints) -> np.ndarray:
    """Joints of a humanoid guessed from a reference body's: the reference's bounding box
    is stretched onto this mesh's (per axis: width, depth, height; both z up and facing
    -y, in an A-pose), and its joints go along. Proportions unlike the reference's (a
    large head, short legs) put some joints off their limb; correct those by clicking."""
    V = np.asarray(vertices, dtype=np.float64)
    R = np.asarray(reference_vertices, dtype=np.float64)
    lo, hi, rlo, rhi = V.min(0), V.max(0), R.min(0), R.max(0)
    scale = (hi - lo) / np.maximum(rhi - rlo, 1e-12)
    return lo + (np.asarray(reference_joints, dtype=np.float64) - rlo) * scale


class KeypointPicker:
    """Keypoints placed on a character one click at a time.

    Parameters
    ----------
    vertices : (n, 3) array, the character at rest (metres, z up)
    faces : (m, 3) int array
    names : sequence of str, the keypoints to place, in the order they are asked for
    ring : float, see `faces_around`
    """

    def __init__(self, vertices, faces, names, ring: float = 0.02):
        self.vertices = np.asarray(vertices, dtype=np.float64)
        self.faces = np.asarray(faces, dtype=np.int64)
        if self.vertices.ndim != 2 or self.vertices.shape[1] != 3:
            raise ValueError(f"vertices should have shape (n, 3), got {self.vertices.shape}")
        if self.faces.ndim != 2 or self.faces.shape[1] != 3 or len(self.faces) == 0:
            raise ValueError(f"faces should have shape (m, 3) with m >= 1, got {self.faces.shape}")
        self.names = [str(n) for n in names]
        if len(set(self.names)) != len(self.names) or not self.names:
            raise ValueError(f"names should be distinct and not empty, got {self.names}")
        self.ring = float(ring)
        # the joint search needs outward normals: a mesh wound inwards (negative enclosed
        # volume) is searched with its faces turned (the annotation's indices are the same)
        from smf_lite.evaluation.quality import enclosed_volume

        try:
            volume = float(enclosed_volume(self.vertices, self.faces)[0])
        except ValueError:  # a boundary no cap closes (a non-manifold edge): the faces'
            x = self.vertices[self.faces] - self.vertices.mean(0)   # signed volume about
            volume = float(np.linalg.det(x).sum())                 # the centroid
        self._outward = self.faces if volume >= 0 else self.faces[:, ::-1].copy()
        self.placed: dict[str, np.ndarray] = {}   # name -> face indices
        self.joints: dict[str, np.ndarray] = {}   # name -> (3,) the joint it was placed at
        self.current = self.names[0]
        self._on_change = []

    def place_automatically(self, reference_vertices, reference_joints) -> None:
        """Place every name from its `automatic_joints` guess: the guess itself when it lies
        inside the body, else the joint under the face centroid nearest to it.
        ``reference_joints`` (K, 3) in ``names`` order."""
        J = np.asarray(reference_joints, dtype=np.float64)
        if J.shape != (len(self.names), 3):
            raise ValueError(f"reference_joints should have shape ({len(self.names)}, 3), "
                             f"got {J.shape}")
        guess = automatic_joints(self.vertices, reference_vertices, J)
        C = self.vertices[self.faces].mean(1)
        for name, g in zip(self.names, guess):
            if not _inside(self.vertices, self.faces, g):
                g = joint_under(self.vertices, self._outward,
                                C[np.argmin(np.linalg.norm(C - g, axis=1))])
            self.joints[name] = g
            self.placed[name] = faces_around(self.vertices, self.faces, g, self.ring)
        rest = self.missing()
        self.current = rest[0] if rest else self.names[0]
        self._changed()

    def missing(self) -> list[str]:
        """Names not placed yet, in asking order."""
        return [n for n in self.names if n not in self.placed]

    def place(self, name: str, surface_point) -> np.ndarray:
        """Place ``name`` under a clicked surface point; returns its faces."""
        faces = self._place(name, surface_point)
        self._changed()
        return faces

    def _changed(self):
        for fn in self._on_change:
            fn()

    def _place(self, name, surface_point):
        if name not in self.names:
            raise ValueError(f"name should be one of {self.names}, got {name!r}")
        p = np.asarray(surface_point, dtype=np.float64)
        if p.shape != (3,) or not np.isfinite(p).all():
            raise ValueError(f"surface_point should be 3 finite numbers, got {surface_point!r}")
        joint = joint_under(self.vertices, self._outward, p)
        self.joints[name] = joint
        self.placed[name] = faces_around(self.vertices, self.faces, joint, self.ring)
        return self.placed[name]

    def pick(self, surface_point) -> str:
        """A click: place the current keypoint there, then make the next missing one
        current (the same one again when none is missing). Returns the name placed."""
        name = self.current
        self._place(name, surface_point)
        rest = self.missing()
        if rest:
            later = [n for n in rest if self.names.index(n) > self.names.index(name)]
            self.current = (later or rest)[0]
        self._changed()
        return name

    def keypoints(self) -> np.ndarray:
        """(K, 3) keypoints of the placed names (face-centroid means), NaN where missing."""
        C = self.vertices[self.faces].mean(1)
        return np.array([C[self.placed[n]].mean(0) if n in self.placed else [np.nan] * 3
                         for n in self.names])

    def save(self, path) -> Path:
        """Write the annotation JSON (``animate --annotation``), once every name is placed."""
        from smf_lite.io.keypoints import save_annotation

        missing = self.missing()
        if missing:
            raise InputError(f"annotation {Path(path).name}: {len(missing)} of the "
                             f"{len(self.names)} keypoints are not placed yet: {missing}")
        return save_annotation(path, {n: self.placed[n] for n in self.names},
                               n_faces=len(self.faces))

    # ------------------------------------------------------------------ the view

    def scene(self, off_screen=None, window_size=(520, 640)):
        """A pyvista plotter with the character, the placed keypoints as spheres and
        surface point picking wired to `pick` (left click)."""
        import pyvista as pv

        from smf_lite.viz import default_camera, to_polydata

        plotter = pv.Plotter(notebook=off_screen is None, off_screen=off_screen,
                             window_size=list(window_size))
        plotter.add_mesh(to_polydata(self.vertices, self.faces), color="lightsteelblue",
                         smooth_shading=True, pickable=True, opacity=0.55, name="character")
        plotter.camera_position = default_camera(self.vertices)

        def redraw():
            K = self.keypoints()
            ok = np.isfinite(K).all(1)
            if ok.any():
                plotter.add_points(K[ok], color="crimson", point_size=14,
                                   render_points_as_spheres=True, pickable=False,
                                   name="keypoints")
            left = len(self.missing())
            plotter.add_text(f"click: {self.current}   ({left} to place)" if left else
                             f"all {len(self.names)} placed (click to move {self.current})",
                             font_size=10, name="status")
            plotter.render()

        def clicked(point, *_):
            if point is not None:
                self.pick(point)

        self._on_change = [redraw]  # one view at a time: a new scene replaces the last
        plotter.enable_surface_point_picking(callback=clicked, show_message=False,
                                             show_point=False, left_clicking=True)
        redraw()
        return plotter

    def view(self):
        """Live (``view_mode() == "live"``): the clickable 3D view and a name list to choose
        the next keypoint. Static: a picture of the keypoints placed so far."""
        from smf_lite.viz import show_images, view_mode

        if view_mode() != "live":
            plotter = self.scene(off_screen=True)
            image = plotter.screenshot(return_img=True)
            plotter.close()
            self._on_change = []
            show_images([image], [f"{len(self.placed)} of {len(self.names)} keypoints placed"],
                        width=4)
            return None
        import ipywidgets

        from smf_lite.viz import keep_offline

        plotter = self.scene()
        names = ipywidgets.Dropdown(options=self.names, value=self.current,
                                    description="next")
        status = ipywidgets.HTML()

        def sync():
            names.value = self.current
            status.value = (f"{len(self.placed)} of {len(self.names)} placed; missing: "
                            f"{', '.join(self.missing()) or 'none'}")

        def chosen(change):
            if change["new"] != self.current:
                self.current = change["new"]
                self._changed()  # the view's "click: ..." line follows the list

        names.observe(chosen, names="value")
        self._on_change.append(sync)
        sync()
        keep_offline()
        viewer = plotter.show(jupyter_backend="trame", return_viewer=True,
                              jupyter_kwargs={"collapse_menu": True})
        return ipywidgets.VBox([ipywidgets.HBox([names, status]), viewer])

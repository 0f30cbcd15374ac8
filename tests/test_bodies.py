"""Bodies and learning meshes: phenotype spread, held-out extremes, correspondence."""
import numpy as np
import pytest

from data_tools import bodies as B


def _edges(faces):
    e = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    return np.unique(e, axis=0, return_counts=True)


def _signed_volume(V, F):
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    return np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0


def test_body_validation_errors():
    with pytest.raises(ValueError, match="phenotype key"):
        B.Body("x", {"bmi": 0.5})
    with pytest.raises(ValueError, match=r"phenotype\['age'\]"):
        B.Body("x", {"age": 1.5})
    with pytest.raises(ValueError, match="split"):
        B.Body("x", {}, split="test")
    with pytest.raises(ValueError, match="topology"):
        B.Body("x", {}, topology="quads")
    with pytest.raises(TypeError, match="phenotype"):
        B.Body("x", [0.5])
    with pytest.raises(ValueError, match="name must be one of"):
        B.get_body("nobody")


def test_training_bodies_spread_over_every_phenotype():
    train = B.list_bodies("train")
    assert len(train) >= 8
    assert len({b.name for b in B.ALL_BODIES}) == len(B.ALL_BODIES)
    values = np.array([[b.full_phenotype()[k] for k in B.PHENOTYPE_LABELS] for b in train])
    assert len({tuple(v) for v in values}) == len(train)
    # every phenotype varies across the training bodies
    assert np.all(values.max(0) - values.min(0) >= 0.3), values


def test_unseen_bodies_hold_the_extremes_and_another_triangulation():
    unseen = {b.name: b.full_phenotype() for b in B.list_bodies("unseen_shape")}
    train = [b.full_phenotype() for b in B.list_bodies("train")]
    assert unseen["child"]["age"] < 0.4 and unseen["elder"]["age"] > 0.95
    assert unseen["heavy"]["weight"] > max(p["weight"] for p in train)
    assert unseen["very_tall"]["height"] > max(p["height"] for p in train)
    assert unseen["very_short"]["height"] < min(p["height"] for p in train)
    topologies = {b.topology for b in B.list_bodies("unseen_shape")}
    assert topologies - {"collapse10pc"}, "one held-out body must use another triangulation"
    assert not set(unseen) & {b.name for b in B.list_bodies("train")}


@pytest.mark.parametrize("name, faces", [("collapse3pc", 734), ("collapse5pc", 1226),
                                         ("collapse10pc", 2454), ("qslim2k", 2000)])
def test_learning_mesh_is_a_closed_outward_surface(name, faces):
    mesh = B.learning_mesh(name)
    assert mesh.n_faces == faces
    _, counts = _edges(mesh.faces)
    assert np.all(counts == 2), "every edge must be shared by exactly two faces"
    V = mesh.from_full(B.rest_full({}))
    n_edges = len(counts)
    assert mesh.n_vertices - n_edges + mesh.n_faces == 2  # genus 0, one component
    assert _signed_volume(V, mesh.faces) > 0.03  # outward, about a body's volume in m^3
    assert np.allclose(mesh.vertex_weights.sum(1), 1.0)
    assert np.allclose(mesh.lift_weights.sum(1), 1.0)


def test_correspondence_is_exact_affine_and_lifts_back():
    mesh = B.learning_mesh("collapse10pc")
    full = B.rest_full({"age": 0.9, "weight": 0.8})
    coarse = mesh.from_full(full)
    # exact: a coarse vertex is its barycentric combination, computed naively here
    i = 123
    naive = sum(mesh.vertex_weights[i, k] * full[mesh.vertex_source[i, k]] for k in range(3))
    assert np.allclose(coarse[i], naive)
    # affine maps commute with the correspondence (it is linear with weights summing to 1)
    R = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    assert np.allclose(mesh.from_full(full @ R.T * 2.0 + 1.0), coarse @ R.T * 2.0 + 1.0)
    # batched frames
    assert mesh.from_full(np.stack([full, full + 1.0])).shape == (2, mesh.n_vertices, 3)
    # lifting the coarse mesh back lands near the full-resolution surface
    err = np.linalg.norm(mesh.lift_vertices(coarse) - full, axis=1)
    assert np.median(err) < 0.005 and err.max() < 0.06
    jac = np.arange(mesh.n_faces * 9, dtype=float).reshape(mesh.n_faces, 3, 3)
    lifted = mesh.lift_face_values(jac)
    assert lifted.shape == (mesh.full_faces.shape[0], 3, 3)
    assert np.array_equal(lifted[7], jac[mesh.face_parent[7]])


def test_learning_mesh_bad_shapes():
    mesh = B.learning_mesh("collapse10pc")
    with pytest.raises(ValueError, match="full_vertices must have shape"):
        mesh.from_full(np.zeros((10, 3)))
    with pytest.raises(ValueError, match="vertices must have shape"):
        mesh.lift_vertices(np.zeros((10, 3)))
    with pytest.raises(ValueError, match="values must have shape"):
        mesh.lift_face_values(np.zeros(3))
    with pytest.raises(ValueError, match="name must be one of"):
        B.learning_mesh("collapse7pc")


def test_body_heights_follow_the_phenotypes():
    def height(name):
        V = B.rest_full(B.get_body(name).full_phenotype())
        return np.ptp(V[:, 2])

    h_train = [height(b.name) for b in B.list_bodies("train")]
    assert height("very_tall") > max(h_train) + 0.1
    assert height("very_short") < min(h_train)
    assert height("child") < min(h_train) - 0.1
    assert 1.2 < min(h_train) and max(h_train) < 2.2
    # the coarse rest of two bodies differs; the same body gives the same mesh
    a = B.rest_coarse(B.get_body("heavy"))
    assert np.array_equal(a, B.rest_coarse(B.get_body("heavy")))
    assert np.abs(a - B.rest_coarse(B.get_body("very_tall"))).max() > 0.05

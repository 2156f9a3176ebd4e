"""Scene maths of the studio: ray-plane and ray-mesh hits, feature vectors placed in the scene."""

import numpy as np
import trimesh

from smm_studio.sketch import feature_groups
from smm_studio.studio.geometry import SurfaceHits, box_edges, ray_plane, segment_prisms, to_scene


def test_ray_plane_hits_in_front_only():
    hit = ray_plane(np.array([1.0, 2.0, 10.0]), np.array([0.0, 0.0, -1.0]), np.array([0.0, 0.0, 1.0]), 3.0)
    np.testing.assert_allclose(hit, [1.0, 2.0, 3.0])
    assert ray_plane(np.array([0.0, 0.0, 10.0]), np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, 1.0]), 3.0) is None
    assert ray_plane(np.zeros(3), np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0]), 3.0) is None


def test_surface_hits_find_the_nearest_face():
    box = trimesh.creation.box(extents=(2.0, 2.0, 2.0))
    far = trimesh.creation.box(extents=(2.0, 2.0, 2.0))
    far.apply_translation((0.0, 0.0, -5.0))
    hits = SurfaceHits([far, box])
    np.testing.assert_allclose(hits.nearest(np.array([0.3, -0.2, 10.0]), np.array([0.0, 0.0, -1.0])),
                               [0.3, -0.2, 1.0])
    assert hits.nearest(np.array([5.0, 5.0, 10.0]), np.array([0.0, 0.0, -1.0])) is None
    assert SurfaceHits([]).nearest(np.zeros(3), np.array([0.0, 0.0, 1.0])) is None


def test_to_scene_places_planar_groups_at_their_height():
    groups = feature_groups(("tip_x", "tip_y", "tip_z", "object_x", "object_y"))
    values = np.array([[1.0, 2.0, 3.0, 4.0, 5.0]])
    np.testing.assert_allclose(to_scene(values, groups[0], 0.0), [[1.0, 2.0, 3.0]])
    np.testing.assert_allclose(to_scene(values, groups[1], -0.275), [[4.0, 5.0, -0.275]])


def test_box_edges_are_the_twelve_edges():
    edges = box_edges(np.zeros(3), np.array([1.0, 2.0, 3.0]))
    lengths = sorted(np.linalg.norm(edges[:, 1] - edges[:, 0], axis=1).round(6))
    assert lengths == [1.0] * 4 + [2.0] * 4 + [3.0] * 4


def test_segment_prisms_cover_the_segments_and_drop_zero_length_ones():
    segments = np.array([[[0.0, 0.0, 0.0], [2.0, 0.0, 0.0]], [[1.0, 1.0, 0.0], [1.0, 1.0, 3.0]],
                         [[5.0, 5.0, 5.0], [5.0, 5.0, 5.0]]])
    vertices, faces = segment_prisms(segments, 0.1)
    assert vertices.shape == (12, 3) and faces.shape == (12, 3) and faces.max() == 11
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    # Each prism's vertices lie within half the width of its segment's axis, and its faces point outwards.
    for k, (a, b) in enumerate(segments[:2]):
        rel = vertices[6 * k: 6 * k + 6] - a
        axis = (b - a) / np.linalg.norm(b - a)
        np.testing.assert_allclose(np.linalg.norm(rel - np.outer(rel @ axis, axis), axis=1), 0.05, rtol=1e-5)
        centre = (a + b) / 2
        tri = mesh.triangles_center[6 * k: 6 * k + 6]
        assert (np.einsum("ij,ij->i", mesh.face_normals[6 * k: 6 * k + 6], tri - centre) > 0).all()
    assert segment_prisms(np.zeros((0, 2, 3)), 0.1)[1].shape == (0, 3)

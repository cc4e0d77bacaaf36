"""Scene loading: glTF graph flattening, up axis / front / scale into the z-up frame, stage configs, bad files."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import trimesh

from falcon.sim.navigation.navgrid import build_navgrid
from falcon.sim.navigation.occupancy import detect_floor_z
from falcon.sim.scenes.loading import load_scene
from falcon.sim.scenes.scene import frame_transform
from falcon.errors import FalconInputError


def up_facing_area_fraction(mesh: trimesh.Trimesh) -> float:
    return float(mesh.area_faces[mesh.face_normals[:, 2] > 0.95].sum() / mesh.area)


def test_simple_room_is_z_up_with_floor_at_the_bottom(shared_scenes):
    scene = load_scene(shared_scenes / "simple_room.glb")
    assert scene.meta["up"] == "z" and scene.meta["up_source"] == "detected"
    lo, hi = scene.mesh.bounds
    assert hi[0] - lo[0] == pytest.approx(10.53, abs=0.05) and hi[1] - lo[1] == pytest.approx(10.85, abs=0.05)
    floor_z = detect_floor_z(scene.mesh)
    assert floor_z == pytest.approx(0.145, abs=0.01)
    assert floor_z - lo[2] < 0.25  # the floor slab is the bottom of the scene
    # The glTF node transforms are applied: the 2 m box (node Cube.001) stands at (2.37, -1.39).
    grid = build_navgrid(scene)
    assert not grid.free[tuple(grid.world_to_cell([2.37, -1.39]))]
    assert grid.free[tuple(grid.world_to_cell([-3.0, 3.0]))]


def test_stage_floor1_is_y_up_scaled_with_a_horizontal_floor(shared_scenes):
    scene = load_scene(shared_scenes / "stage_floor1.glb", up="y", scale=2.0)
    lo, hi = scene.mesh.bounds
    np.testing.assert_allclose([lo[0], lo[1], hi[0], hi[1]], [-20.0, -20.0, 20.0, 20.0], atol=0.01)
    assert up_facing_area_fraction(scene.mesh) > 0.6  # the floor faces +z
    floor_z = detect_floor_z(scene.mesh)
    assert floor_z == pytest.approx(0.0, abs=0.1)
    # A terrain: the floor is the bulk of the surface, with a few pits (< 20 %) under it.
    z, area = scene.mesh.triangles_center[:, 2], scene.mesh.area_faces
    assert area[z < floor_z - 0.2].sum() < 0.2 * scene.mesh.area
    assert area[np.abs(z - floor_z) < 0.2].sum() > 0.6 * scene.mesh.area
    assert build_navgrid(scene).free_area_m2 > 0.6 * 40 * 40
    # The same file read as z-up stands on its edge: the up argument is used.
    wrong = load_scene(shared_scenes / "stage_floor1.glb", up="z", scale=2.0)
    assert wrong.mesh.extents[2] == pytest.approx(40.0, abs=0.01)
    assert up_facing_area_fraction(wrong.mesh) < 0.05


def test_detected_up_axis_matches_the_shared_scenes(shared_scenes):
    assert load_scene(shared_scenes / "stage_floor1.glb").meta["up"] == "y"
    assert load_scene(shared_scenes / "chair.glb").meta["up"] == "y"


def test_stage_config_beside_the_mesh_is_read(shared_scenes, tmp_path):
    glb = tmp_path / "stage_floor1.glb"
    shutil.copy(shared_scenes / "stage_floor1.glb", glb)
    (tmp_path / "stage_floor1.stage_config.json").write_text(
        json.dumps({"render_asset": "stage_floor1.glb", "up": [0, 1, 0], "front": [0, 0, -1], "scale": [2, 2, 2]}))
    scene = load_scene(glb)
    assert scene.meta["up_source"] == "stage_config"
    np.testing.assert_allclose(scene.mesh.bounds[:, :2], [[-20, -20], [20, 20]], atol=0.01)
    assert scene.mesh.extents[2] < 4.0
    # Explicit arguments win over the config.
    assert load_scene(glb, scale=1.0).mesh.extents[0] == pytest.approx(20.0, abs=0.01)


def test_front_axis_and_frame_round_trip(tmp_path):
    mesh = trimesh.creation.box(extents=(1.0, 2.0, 3.0))
    mesh.export(tmp_path / "box.obj")
    (tmp_path / "box.stage_config.json").write_text(json.dumps({"up": [0, 1, 0], "front": [1, 0, 0]}))
    scene = load_scene(tmp_path / "box.obj")
    # front (file x) -> project y, up (file y) -> project z, right = front x up (file z) -> project x.
    np.testing.assert_allclose(scene.mesh.extents, [3.0, 1.0, 2.0], atol=1e-6)
    pts = np.array([[1.0, 2.0, 3.0], [-0.5, 0.0, 4.0]])
    np.testing.assert_allclose(scene.to_file_frame(scene.from_file_frame(pts)), pts, atol=1e-12)
    np.testing.assert_allclose(frame_transform("y")[:3, :3] @ [0, 1, 0], [0, 0, 1])
    np.testing.assert_allclose(frame_transform("y")[:3, :3] @ [0, 0, -1], [0, 1, 0])  # Habitat front
    assert np.linalg.det(frame_transform("y")[:3, :3]) == pytest.approx(1.0)


def test_gltf_node_transforms_are_flattened(tmp_path):
    graph = trimesh.Scene()
    unit = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    graph.add_geometry(unit, node_name="a", transform=trimesh.transformations.translation_matrix([5.0, 0.5, 0.0]))
    graph.add_geometry(unit, node_name="b", transform=trimesh.transformations.translation_matrix([-5.0, 0.5, 0.0]))
    path = tmp_path / "two.glb"
    path.write_bytes(graph.export(file_type="glb"))
    scene = load_scene(path, up="y")
    assert len(scene.mesh.faces) == 24
    # glTF y-up (x, y, z) -> project (x, -z, y): both boxes stand on z = 0.
    np.testing.assert_allclose(scene.mesh.bounds, [[-5.5, -0.5, 0.0], [5.5, 0.5, 1.0]], atol=1e-6)


def test_bad_files_raise_one_clear_error(tmp_path, shared_scenes):
    with pytest.raises(FalconInputError, match="missing.glb: file not found"):
        load_scene(tmp_path / "missing.glb")
    corrupt = tmp_path / "corrupt.glb"
    corrupt.write_bytes(b"this is not a glb file")
    with pytest.raises(FalconInputError, match="corrupt.glb: cannot read the mesh"):
        load_scene(corrupt)
    empty = tmp_path / "empty.obj"
    empty.write_text("")
    with pytest.raises(FalconInputError, match="empty.obj: the mesh is empty"):
        load_scene(empty)
    other = tmp_path / "scene.fbx"
    other.write_text("x")
    with pytest.raises(FalconInputError, match="unsupported file type '.fbx'; accepted: .glb"):
        load_scene(other)
    with pytest.raises(FalconInputError, match="field 'up'"):
        load_scene(shared_scenes / "chair.glb", up="x")
    glb = tmp_path / "chair.glb"
    shutil.copy(shared_scenes / "chair.glb", glb)
    (tmp_path / "chair.stage_config.json").write_text(json.dumps({"up": "y"}))
    with pytest.raises(FalconInputError, match="chair.stage_config.json: field 'up': expected a list of 3 numbers"):
        load_scene(glb)
    (tmp_path / "chair.stage_config.json").write_text(json.dumps({"up": [0, 1, 0], "front": [0, 1, 0]}))
    with pytest.raises(FalconInputError, match="not perpendicular"):
        load_scene(glb)
    # A chair alone has no floor to navigate on.
    with pytest.raises(FalconInputError, match="no floor"):
        build_navgrid(load_scene(shared_scenes / "chair.glb"))

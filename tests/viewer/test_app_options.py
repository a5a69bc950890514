"""The app with a CNN (6-DoF arrow, crop dot, predictions stored) and with remapped hotkeys."""

from __future__ import annotations

import numpy as np

from annotator.catalog import SceneEntry
from annotator.cnn_scorer import CnnScorer
from annotator.hotkeys import Hotkeys
from store.candidates import Candidates
from tests.annotator.labelled_db import tiny_checkpoint
from tests.annotator.synthetic import GRIPPER
from viewer.crop_view import DOT_RGB


def test_with_a_model_the_gripper_follows_the_predicted_approach(make_served, tmp_path):
    scorer = CnnScorer.load(tiny_checkpoint(tmp_path / "tiny"), GRIPPER)
    served = make_served(scorer=scorer)
    view = served.connect()
    index = view.state.selected
    v = view.grasps.detail(index, scorer).v[0]
    assert np.allclose(view.gripper.T_camera_gripper[:3, 2], -v / np.linalg.norm(v))
    assert np.allclose(view.prediction.starts[0], view.grasps.candidates.center_m[index] + v, atol=1e-6)
    assert len(view.prediction.starts) == 2  # the 4-DoF arrow beside it, for comparison
    image = view.gui.crop.image
    assert np.any(np.all(image == DOT_RGB, axis=-1))  # the predicted dot is drawn
    ids, scores, _ = served.store.predictions(scorer.version, scene_id=view.scene_id)
    assert len(ids) == len(view.grasps) and np.allclose(np.sort(scores), np.sort(view.grasps.scores), atol=1e-6)
    view.label("feasible")
    assert served.store.events()[0].model_version == scorer.version
    assert "CNN score" in view.gui.candidate.content


def test_remapped_hotkeys_are_registered_per_client(make_served):
    served = make_served(hotkeys=Hotkeys(feasible="J", infeasible="K", next="arrowright"))
    view = served.connect()
    assert view.gui.commands["feasible"].hotkey == "J"
    assert view.gui.commands["infeasible"].hotkey == "K"
    assert view.gui.commands["next"].hotkey == "arrowright"
    assert view.gui.commands["skip"].hotkey == "S"


def test_a_scene_without_candidates_and_a_broken_scene_keep_the_app_running(make_served, tmp_path):
    broken = SceneEntry("broken", path=tmp_path / "missing.tiff")
    served = make_served(sampler=lambda scene: Candidates.empty(scene.scene_id), extra_entries=(broken,))
    catalog = served.app.catalog
    view = served.connect()
    assert view.state.selected is None and view.state.shown == 0
    assert "no candidate selected" in view.gui.candidate.content
    view.label("feasible")  # nothing selected: nothing written
    assert served.store.events() == []
    view.open_scene(len(catalog.entries) - 1)
    assert view.state.status.startswith("Cannot open scene") and view.state.scene_index == 0


def test_the_view_moves_only_when_the_selection_leaves_it_or_on_c(served):
    import numpy as np

    from viewer.frames import transform

    view = served.connect("ana")
    cam = view.client.camera
    far = np.asarray(cam.look_at) + np.array([0.0, 0.0, 1.5])  # step back: an overview
    cam.position = far
    view.next()
    assert np.allclose(cam.position, far, atol=1e-6)  # still in view: the camera stays put
    centre = transform(view.scene_view.T_world_camera, view.grasps.candidates.center_m[view.state.selected])
    assert view.in_view(centre)
    cam.look_at = centre + np.array([5.0, 0.0, 0.0])  # look far away: the next one is out of view
    view.next()
    new = transform(view.scene_view.T_world_camera, view.grasps.candidates.center_m[view.state.selected])
    assert np.allclose(cam.look_at, new, atol=1e-6)
    assert np.isclose(
        np.linalg.norm(np.asarray(cam.position) - new), np.linalg.norm(far - centre - [5, 0, 0]), atol=1e-6
    )
    view.centre()
    assert np.linalg.norm(np.asarray(cam.position) - new) <= 0.30 + 1e-6


def test_the_gripper_can_be_hidden(served):
    view = served.connect("ana")
    assert view.gripper.frame.visible
    view.set_show_gripper(False)
    view.next()
    assert not view.gripper.frame.visible and view.gui.show_gripper.value is False
    view.set_show_gripper(True)
    assert view.gripper.frame.visible


def test_unlabelled_candidates_stay_visible_on_the_grey_intensity_cloud(served):
    from annotator.queue import NONE
    from viewer.candidate_overlay import LABEL_COLORS, UNLABELLED_ON_GREY

    view = served.connect("ana")
    free = int(np.flatnonzero(view.session.labels.codes == NONE)[0])
    jaws = lambda: view.client.scene.get_handle_by_name("/bin/candidates/jaws")  # noqa: E731
    k = int(np.flatnonzero(view.candidates.shown == free)[0])
    view.set_cloud_color("depth")  # the full rainbow (the default is the muted depth colouring)
    assert tuple(jaws().colors[2 * k, 0]) == LABEL_COLORS[NONE]
    view.set_cloud_color("intensity")
    assert tuple(jaws().colors[2 * k, 0]) == UNLABELLED_ON_GREY
    assert "#00c8ff" in view.gui.legend.content.lower()


def test_labelling_starts_on_the_muted_cloud_with_lines_in_pixels(served):
    from annotator.queue import NONE
    from viewer.candidate_overlay import UNLABELLED_ON_GREY
    from viewer.state import MUTED_DEPTH

    view = served.connect("ana")
    assert view.state.cloud_color == MUTED_DEPTH and view.gui.cloud_color.value == MUTED_DEPTH
    colors = np.asarray(view.scene_view.cloud.colors, np.int64).reshape(-1, 3)
    assert float(np.mean(colors.max(axis=1) - colors.min(axis=1))) < 80  # greyish: little of the rainbow
    free = int(np.flatnonzero(view.session.labels.codes == NONE)[0])
    k = int(np.flatnonzero(view.candidates.shown == free)[0])
    scene = view.client.scene
    assert tuple(scene.get_handle_by_name("/bin/candidates/jaws").colors[2 * k, 0]) == UNLABELLED_ON_GREY
    for name, least_px in (("jaws", 3.0), ("sides", 1.5), ("selected", 5.0)):
        handle = scene.get_handle_by_name(f"/bin/candidates/{name}")
        assert handle.thickness_units == "screen" and handle.thickness >= least_px, name

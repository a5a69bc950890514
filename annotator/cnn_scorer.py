"""The trained grasp CNN as a :class:`annotator.grasps.Scorer` (``model.inference`` behind it)."""

from __future__ import annotations

import threading
from collections import OrderedDict
from pathlib import Path

import numpy as np

from annotator.grasps import GraspDetails
from model.checkpoint import model_version
from model.crops import CropSources, display_height, extract_crops
from model.gripper import Gripper
from model.inference import GraspModel, approach_for, load_model, score_candidates
from store.candidates import Candidates
from store.scene import Scene

#: scenes whose crop source images a scorer keeps (about 10 MB each per anti-aliasing box size)
SOURCE_SCENES = 2


class CnnScorer:
    """Scores with the quality head; approach (pose decoder) and crops only for candidates shown."""

    def __init__(self, model: GraspModel, gripper: Gripper, version: str, max_tilt_rad: float | None = None) -> None:
        self.model = model
        self.gripper = gripper
        self._version = version
        #: approaches tilted more than this from the view axis are turned back to it (None: as predicted)
        self.max_tilt_rad = max_tilt_rad
        #: crop source images of the scenes detailed last (scene id -> sources), newest last
        self._sources: OrderedDict[str, CropSources] = OrderedDict()
        self._sources_lock = threading.Lock()

    @classmethod
    def load(cls, folder: Path | str | None, gripper: Gripper, max_tilt_rad: float | None = None) -> CnnScorer:
        model = load_model(folder)
        path = model.checkpoint.path or Path(folder or ".")
        return cls(model, gripper, model_version(path if path.is_dir() else path.parent), max_tilt_rad)

    @property
    def version(self) -> str | None:
        return self._version

    def score(self, scene: Scene, candidates: Candidates) -> np.ndarray:
        if not len(candidates):
            return np.zeros(0, np.float32)
        scores, _crops = score_candidates(self.model, scene, candidates)
        return np.asarray(scores, dtype=np.float32)

    def _crop_sources(self, scene: Scene) -> CropSources:
        """The scene's crop source images, kept for the last :data:`SOURCE_SCENES` scenes."""
        with self._sources_lock:
            sources = self._sources.get(scene.scene_id)
            if sources is None:
                sources = self._sources[scene.scene_id] = CropSources(scene.depth, scene.valid)
                while len(self._sources) > SOURCE_SCENES:
                    self._sources.popitem(last=False)
            self._sources.move_to_end(scene.scene_id)
            return sources

    def details(self, scene: Scene, candidates: Candidates) -> GraspDetails:
        # cut once (shown, and fed to the decoder), from the scene's cached source images
        crops = extract_crops(scene, candidates, self.model.crop, sources=self._crop_sources(scene))
        approach = approach_for(
            self.model,
            scene,
            candidates,
            np.arange(len(candidates)),
            self.gripper,
            crops=crops,
            max_tilt_rad=self.max_tilt_rad,
        )
        return GraspDetails(
            v=np.asarray(approach.vector_m, dtype=np.float64),
            crops=display_height(crops.images),
            peak_crop=np.asarray(approach.dot_crop, dtype=np.float64),
            image_to_crop=crops.image_to_crop,
        )

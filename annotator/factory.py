"""The composition root of the app: the reader, sampler, scorer and scene catalog built from options.

``binpick serve``, the app benchmark and the viewer tests build what they serve here, so the
wiring (which sampler, which model, what to do when there is none) is written once. How a scene
is sampled (:class:`SceneSampling`) is shared with ``binpick predict`` and ``binpick picks
import``: the same scene and gripper get the same candidate ids in all three.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path

from annotator.catalog import SceneCatalog, SceneEntry, SceneReader
from annotator.grasps import Sampler, SamplerQualityScorer, Scorer
from annotator.labels import LabelBook
from model.gripper import Gripper
from model.guards import GuardConfig, GuardReport
from model.sampling import RegionOfInterest, SamplerConfig
from store.candidates import Candidates
from store.read import ReadOptions, read_scene
from store.scene import Scene
from store.synthetic import heap_height_m


def make_reader(options: ReadOptions | None = None) -> SceneReader:
    """Scene files read with ``options`` (the scene-reading flags of ``binpick inspect``):
    ``reader(path)``, or ``reader(path, capture)`` for one capture of a multi-capture file camera."""
    base = options or ReadOptions()

    def reader(path: Path, capture: str | None = None) -> Scene:
        return read_scene(path, base if capture is None else dataclasses.replace(base, capture=capture))

    return reader


@dataclasses.dataclass(frozen=True)
class SceneSampling:
    """How a scene's candidates are sampled: the one configuration of ``binpick serve`` (the app),
    ``binpick predict`` and ``binpick picks import``, so the same scene and gripper give the same
    candidate ids in all three (an operator's labels, the ids predict prints and a robot's pick
    log all name the same candidates).

    config: the sampler (:class:`model.sampling.SamplerConfig`); guards: the real-depth guards
    (:class:`model.guards.GuardConfig`; a scene with a ground-truth sidecar gets its synthetic
    heap's height, :func:`store.synthetic.heap_height_m`); roi: contacts only inside this region
    (None: the whole image). The defaults are the app's with no flags, which is how ``picks
    import`` samples a scene new to the database.
    """

    config: SamplerConfig = dataclasses.field(default_factory=SamplerConfig)
    guards: GuardConfig = dataclasses.field(default_factory=GuardConfig)
    roi: RegionOfInterest | None = None

    @classmethod
    def from_flags(
        cls,
        depth_min_m: float | None = None,
        depth_max_m: float | None = None,
        guards: GuardConfig | None = None,
        roi: RegionOfInterest | None = None,
        max_candidates: int | None = None,
    ) -> SceneSampling:
        """The sampling the shared flags ask for: ``--depth-min-m`` / ``--depth-max-m`` (metres,
        None: estimated per scene), ``--guards.*``, ``--roi-*`` and ``--max-candidates`` (None:
        the sampler's default)."""
        config = SamplerConfig(depth_min_m=depth_min_m, depth_max_m=depth_max_m)
        if max_candidates is not None:
            config = dataclasses.replace(config, max_candidates=max_candidates)
        return cls(config, guards if guards is not None else GuardConfig(), roi)

    def gives_the_apps_ids(self) -> bool:
        """True when every candidate this samples is one the app with no flags samples too (so
        ``picks import`` knows its id on a scene new to the database): the app's configuration, or
        one with a lower ``max_candidates`` (the sampler keeps its best first, the guards then drop
        candidates one by one). The approach-tilt limit (``max_tilt_deg``) turns predicted
        approaches, not candidates, so it does not count."""
        default = SceneSampling()
        config = dataclasses.replace(self.config, max_candidates=default.config.max_candidates)
        guards = dataclasses.replace(self.guards, max_tilt_deg=default.guards.max_tilt_deg)
        fewer = self.config.max_candidates <= default.config.max_candidates
        return self.roi is None and fewer and config == default.config and guards == default.guards

    def sampler(self, gripper: Gripper, warn: Callable[[str], None] | None = None) -> GuardedSampler:
        """The sampler of this configuration for ``gripper``; ``warn`` is told each scene's guard report."""
        return GuardedSampler(gripper, self.config, self.guards, self.roi, warn)


class GuardedSampler:
    """The candidate sampler of ``model.sampling`` behind the real-depth guards
    (:func:`model.guards.guarded_sample`): ``sampler(scene)`` gives the candidates,
    :meth:`sample_with_report` also the guards' report (the working volume the app draws). A scene
    with a ground-truth sidecar gets a synthetic heap's height (:func:`store.synthetic.heap_height_m`)."""

    def __init__(
        self,
        gripper: Gripper,
        config: SamplerConfig,
        guards: GuardConfig,
        roi: RegionOfInterest | None = None,
        warn: Callable[[str], None] | None = None,
    ) -> None:
        self.gripper, self.config, self.guards, self.roi, self.warn = gripper, config, guards, roi, warn

    def sample_with_report(self, scene: Scene) -> tuple[Candidates, GuardReport]:
        from model.guards import guard_line, guarded_sample

        guards = self.guards.with_heap_height(heap_height_m(scene.source.path))  # a synthetic heap's height
        candidates, _, report = guarded_sample(scene, self.gripper, self.config, guards, self.roi)
        if self.warn is not None:
            self.warn(f"{scene.source.path}: {guard_line(report.to_dict())}")
        return candidates, report

    def __call__(self, scene: Scene) -> Candidates:
        return self.sample_with_report(scene)[0]


def make_sampler(
    gripper: Gripper,
    config: SamplerConfig | None = None,
    guards: GuardConfig | None = None,
    roi: RegionOfInterest | None = None,
    warn: Callable[[str], None] | None = None,
) -> GuardedSampler:
    """The candidate sampler of ``model.sampling`` for this gripper (default :class:`SamplerConfig`),
    behind the real-depth guards (default :class:`GuardConfig`, on), inside ``roi`` when given;
    ``warn`` is told each scene's guard report. All defaults: the app's (:class:`SceneSampling`)."""
    sampling = SceneSampling(config or SamplerConfig(), guards if guards is not None else GuardConfig(), roi)
    return sampling.sampler(gripper, warn)


def make_scorer(
    gripper: Gripper,
    model: Path | None = None,
    use_model: bool = True,
    warn: Callable[[str], None] | None = None,
    max_tilt_rad: float | None = None,
) -> Scorer:
    """The CNN of checkpoint ``model`` (None: the committed default model), or the sampler's quality.

    use_model False: the sampler's quality, no model loaded. When ``model`` is None and there is no
    default model, the sampler's quality too, and ``warn`` is told why. max_tilt_rad: the CNN's
    approaches tilted more than this from the view axis are turned back to it (the tilt guard).
    """
    if not use_model:
        return SamplerQualityScorer(gripper)
    from annotator.cnn_scorer import CnnScorer
    from model.inference import DEFAULT_MODEL

    if model is None and not (DEFAULT_MODEL / "model.json").exists():
        if warn is not None:
            warn(f"no default model at {DEFAULT_MODEL}; showing the sampler's quality")
        return SamplerQualityScorer(gripper)
    return CnnScorer.load(model, gripper, max_tilt_rad=max_tilt_rad)


def make_catalog(
    entries: list[SceneEntry],
    gripper: Gripper,
    book: LabelBook,
    *,
    reader: SceneReader | None = None,
    sampler: Sampler | None = None,
    scorer: Scorer | None = None,
    cache_size: int = 4,
) -> SceneCatalog:
    """The scene catalog the app serves: ``reader`` / ``sampler`` / ``scorer`` default to
    :func:`make_reader`, :func:`make_sampler` and the sampler's quality."""
    return SceneCatalog(
        entries,
        reader or make_reader(),
        sampler or make_sampler(gripper),
        scorer or SamplerQualityScorer(gripper),
        gripper,
        book,
        cache_size=cache_size,
    )

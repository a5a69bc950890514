"""Antipodal grasp candidates from depth edges (METHOD.md steps 1-4).

1. **Edges.** Depth is filled for edge detection only: dropouts (holes that are small or whose
   rim lies on one surface) from their rim, the other holes (stereo shadows, unlit background)
   with the local background depth (the farthest measured within ``background_px``), so an object standing out
   of its surroundings has an edge where it meets a shadow. The filled depth is smoothed; its
   Sobel gradient (metres of depth per pixel) goes to ``cv2.Canny``'s 16-bit ``dx, dy``
   overload, its hysteresis thresholds given as depth steps between neighbouring pixels. With ``holes="ignore"`` the gradient
   is zeroed wherever its window touches a hole instead: only measured steps are edges.
2. **Normals** at edge pixels: the image-plane depth gradient, normalised. Depth grows away from
   an object standing out of its surroundings, so the gradient is the *outward* normal.
3. **Pairs.** From each (sub-sampled) edge pixel ``c1`` the sampler steps along the inward
   normal ``-n1``, one pixel per step for a fixed number of vectorised steps (enough for the
   gripper's largest opening at that depth), and takes the first edge pixel met as ``c2``.
   Both contacts are moved onto the near side of their depth step and must have usable depth
   (holes are never contacts); their 3D distance must lie in the gripper's opening range
   (metres); with ``u = (c2 - c1) / |c2 - c1|`` (the 3D stroke, as the width; the normals are
   those of the faces seen edge-on, ``(n, 0)``) both contacts must lie in the friction cone: ``angle(u, n2) <= atan(mu)`` and ``angle(-u, n1) <= atan(mu)``. The second
   test is what rejects the empty space between two adjacent objects, whose normals face each
   other. Each contact must stand ``min_height_m`` above the (filled) depth ``step_probe_px``
   outside it, so a finger has room beside it (no grasps on the floor, on depth-quantisation
   terraces or between two shadows). The region of interest, if any, must contain both
   contacts; the grasp centre must have valid depth.
4. **Suppression.** Near-duplicates (centres within ``nms_radius_px`` and angles within
   ``nms_angle_rad``) are suppressed in favour of the higher friction-cone margin, through a
   grid over centre and angle (no all-pairs matrix), then the best ``max_candidates`` are kept.

No Python loop runs over pixels, edges or pairs. The result depends only on the scene, the
gripper, the config (its ``seed`` picks which edge pixels start a march when there are more than
``max_seeds``) and the region of interest.

The modules, one per step: :mod:`~model.sampling.config` (:class:`SamplerConfig`),
:mod:`~model.sampling.roi` (:class:`RegionOfInterest`), :mod:`~model.sampling.edges` (1 and 2),
:mod:`~model.sampling.pairs` and :mod:`~model.sampling.friction` (3),
:mod:`~model.sampling.suppression` (4), :mod:`~model.sampling.contacts` (the canonical contact
order and ids) and :mod:`~model.sampling.sampler` (all together). Their public names are
importable from ``model.sampling``.
"""

from model.sampling.config import SamplerConfig
from model.sampling.contacts import candidates_from_contacts, canonical_closing
from model.sampling.edges import (
    Background,
    EdgeMap,
    detect_edges,
    fill_holes,
    local_background,
    step_response,
    usable_depth,
)
from model.sampling.friction import contact_friction_angles, friction_cone_angles
from model.sampling.pairs import Pairs, find_pairs, march_to_first_edge, nearest_pixel
from model.sampling.roi import RegionOfInterest
from model.sampling.sampler import sample_candidates, sample_with_edges
from model.sampling.suppression import suppress_duplicates

__all__ = [
    "Background",
    "EdgeMap",
    "Pairs",
    "RegionOfInterest",
    "SamplerConfig",
    "candidates_from_contacts",
    "canonical_closing",
    "contact_friction_angles",
    "detect_edges",
    "fill_holes",
    "find_pairs",
    "friction_cone_angles",
    "local_background",
    "march_to_first_edge",
    "nearest_pixel",
    "sample_candidates",
    "sample_with_edges",
    "step_response",
    "suppress_duplicates",
    "usable_depth",
]

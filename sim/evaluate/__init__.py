"""The paper's experiment in simulation: emptying held-out heaps, 6-DoF against 4-DoF, paired.

Each held-out heap (seeds from 900001, never used for training) is made like the training heaps
(:func:`sim.synth.make_scene`) and then emptied, one pick at a time (:class:`HeapRun`):

1. **A heap state** is the heap as it lies, captured with the Ensenso-like camera. Candidates are
   sampled on the noisy depth inside the bin (:func:`sim.dataset.bin_roi`) and scored by the CNN.
2. **An attempt**: the model's best candidate not yet excluded from this state, with its
   predicted approach (the pose decoder), is judged against the ground truth
   (:meth:`sim.labels.SceneLabeller.judge`: contacts on one part inside the friction cone, not
   mostly occluded, the part's weight held against gravity's torque, the gripper free of
   collisions along its approach): the ``six_dof`` arm. The same candidate judged with the
   approach straight down the camera axis is the ``four_dof`` arm (paired: same state, same
   rectangle). The baselines pick on the same state, each from the candidates it has not yet
   failed on there: ``random`` (a uniformly random candidate), ``topmost`` (the candidate nearest
   the camera), ``analytic`` (no network: the candidate with the sampler's best friction margin);
   all three approach perpendicular to the stroke and as upward as possible, from the depth alone
   (:func:`analytic_approach`). With ``collision_check`` each arm of the model tries first the
   candidates whose gripper, on that arm's approach, hits nothing seen in the depth
   (:mod:`model.collision`); the 4-DoF arm then walks an order of its own, so an attempt pairs
   the two arms on the same state but not always on the same candidate; the 6-DoF arm's grasp is
   then judged straight down as well (``four_dof_same``: the paper's 4-DoF, the same grasp). With
   ``vertical_fallback`` the 6-DoF arm comes straight down where only its predicted approach is
   blocked in the depth.
3. **The 6-DoF arm drives the heap.** After its success the picked part is removed, the rest
   settles again in MuJoCo (:func:`sim.heap.settle_from`) and the new state is captured (a new
   render, new noise). After its failure the failed candidate is excluded from that state and the
   next attempt is made on the same state. A heap ends when the bin is empty, after
   ``max_failures`` consecutive failures, when no candidate is left, or after ``max_attempts``.
   With ``shake_when_blocked`` the 6-DoF arm never tries a candidate the check finds blocked: when
   none free is left on a state the bin is shaken and captured again (a new state, no attempt),
   and ``max_shakes`` shakes in a row without a pick end the heap (``blocked``). The 4-DoF arm
   follows the same rule: on an attempt where it has no free candidate left it abstains (its rate
   is over the attempts it made, discordant counts pair only attempts both arms made). It is
   judged on the 6-DoF arm's attempts only, so a shake while it still had a free candidate costs
   it a chance it would have had. With ``min_score`` too, a candidate the model scores below it
   is not free either, for both arms: the cell shakes rather than trying a grasp its own model
   doubts (a real cell's "minimum grasp quality"). The rate then counts fewer, surer attempts, so
   read it with the clearance and the shakes per pick beside it.
4. **Ceilings** (per state, from the ground-truth labels of every sampled candidate,
   :meth:`sim.labels.SceneLabeller.label`): is there any candidate that succeeds with its best
   approach / straight down, and how often the straight-down approach of a candidate feasible by
   the perpendicular route fails (how often the paper's mechanism is present); each attempt also
   says whether the candidate chosen is feasible at all (what a perfect approach would reach).
5. **Approach errors** (with ceilings, per state, :mod:`sim.evaluate.approach_errors`): for every
   candidate with a labelled approach, the angle between it and the model's predicted approach,
   the analytic direction and the lift of the crop-centre dot.

The package: :mod:`~sim.evaluate.config` (:class:`EvaluateConfig`), :mod:`~sim.evaluate.arms`
(the arms, baselines and the orders they try candidates in), :mod:`~sim.evaluate.heap_run` (the
heap state machine), :mod:`~sim.evaluate.rows` (the typed rows and the rows file: **the row
schema**, every key and its meaning, is there and only there; :func:`sim.evaluate.rows.schema_markdown`
renders it), :mod:`~sim.evaluate.statistics` (the bootstrap over heaps: attempts within one heap
are correlated, so heaps are resampled, not attempts), :mod:`~sim.evaluate.summary` (the per-part
table), :mod:`~sim.evaluate.picklog` (pick-log lines of the attempts), :mod:`~sim.evaluate.run`
(:func:`evaluate`: the whole run, resumable from its rows file).
"""

from sim.evaluate.approach_errors import approach_errors, view_axis_lift
from sim.evaluate.arms import (
    ARMS,
    BASELINES,
    MODEL_ARMS,
    OWN_FOUR,
    TURN_TOP,
    Grasp,
    analytic_approach,
    baseline_order,
    grasp_of,
    model_orders,
)
from sim.evaluate.config import PARTS, EvaluateConfig, part_seed
from sim.evaluate.heap_run import HeapRun, cached_model, evaluate_heap
from sim.evaluate.picklog import pick_records
from sim.evaluate.rows import (
    AttemptRow,
    ConfigRow,
    HeapRow,
    Record,
    StateRow,
    parse_row,
    read_records,
    read_rows,
    schema_markdown,
)
from sim.evaluate.run import evaluate
from sim.evaluate.statistics import bootstrap_ci, bootstrap_lead_ci
from sim.evaluate.summary import approach_error_summary, attempted_ceiling, summarise, summarise_rows_file

__all__ = [
    "ARMS",
    "BASELINES",
    "MODEL_ARMS",
    "OWN_FOUR",
    "PARTS",
    "TURN_TOP",
    "AttemptRow",
    "ConfigRow",
    "EvaluateConfig",
    "Grasp",
    "HeapRow",
    "HeapRun",
    "Record",
    "StateRow",
    "analytic_approach",
    "approach_error_summary",
    "approach_errors",
    "attempted_ceiling",
    "baseline_order",
    "bootstrap_ci",
    "bootstrap_lead_ci",
    "cached_model",
    "evaluate",
    "evaluate_heap",
    "grasp_of",
    "model_orders",
    "parse_row",
    "part_seed",
    "pick_records",
    "read_records",
    "read_rows",
    "schema_markdown",
    "summarise",
    "summarise_rows_file",
    "view_axis_lift",
]

"""Failure kinds, as the paper's appendix sorts its failure cases, computed from the data.

A scene fails when it misses (minFDE₆ above the 2 m miss threshold). Each failed scene gets the
first kind that applies, in :data:`FAILURE_KINDS` order:

1. data defect: the ground truth breaks vehicle bounds
   (:func:`~ftgn.modeling.report.motion.data_defects`), so no forecast could be right;
2. mode missing: the ground truth's maneuver is not the maneuver of any of the K predictions;
3. lane change: the ground truth changes lane (:func:`~ftgn.modeling.report.motion.lane_changes`);
4. inaccurate endpoint: the right maneuver is among the K, but no endpoint is within 2 m.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from ftgn.modeling.metrics import F64, MISS_THRESHOLD_M

I8 = npt.NDArray[np.int8]
B = npt.NDArray[np.bool_]

FAILURE_KINDS: tuple[str, ...] = ("data defect", "mode missing", "lane change",
                                  "inaccurate endpoint")  # fmt: skip
DEFECT, MODE_MISSING, LANE_CHANGE, INACCURATE = range(4)
HIT = -1
"""The code of a scene that does not fail."""
HIT_LABEL = f"no failure (minFDE ≤ {MISS_THRESHOLD_M:g} m)"
DEFINITIONS: dict[str, str] = {
    "data defect": "the ground truth breaks vehicle bounds (speed or acceleration)",
    "mode missing": "the ground-truth maneuver is not among the predictions' maneuvers",
    "lane change": "the ground truth changes lane (drifts across its lanes)",
    "inaccurate endpoint": (
        f"the right maneuver is predicted, but no endpoint is within {MISS_THRESHOLD_M:g} m"
    ),
}


def failure_codes(
    min_fde: F64, gt_maneuver: I8, pred_maneuvers: I8, lane_change: B, defect: B
) -> I8:
    """(S,) failure kind codes (:data:`HIT` for scenes within the miss threshold).

    ``pred_maneuvers`` is (S, K): the maneuver of each prediction."""
    miss = min_fde > MISS_THRESHOLD_M
    found = (pred_maneuvers == gt_maneuver[:, None]).any(axis=1)
    code = np.select(
        [~miss, defect, ~found, lane_change], [HIT, DEFECT, MODE_MISSING, LANE_CHANGE], INACCURATE
    )
    return code.astype(np.int8)


def failure_label(code: int) -> str:
    return HIT_LABEL if code == HIT else FAILURE_KINDS[code]


def failure_counts(codes: I8) -> dict[str, int]:
    """Scenes of each kind (every kind listed, zeros included), then the scenes that do not fail."""
    out = {kind: int((codes == i).sum()) for i, kind in enumerate(FAILURE_KINDS)}
    out[HIT_LABEL] = int((codes == HIT).sum())
    return out


def worst(min_fde: F64, k: int) -> npt.NDArray[np.int64]:
    """Indices of the ``k`` largest minFDE, largest first (ties: the earlier scene first)."""
    order = np.argsort(-min_fde, kind="stable")[: max(k, 0)]
    return order.astype(np.int64)

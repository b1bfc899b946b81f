"""CMU two-person recipe: the salsa couples (subjects 60 + 61) and the shake-hands take."""
from pathlib import Path

import numpy as np

from .common import build_from_bvh, read_tsv

CMU_ACK = ("The data used in this project was obtained from mocap.cs.cmu.edu. "
           "The database was created with funding from NSF EIA-0196217.")
CMU_TEST_SALSA = ("salsa_13", "salsa_14", "salsa_15")
# Every salsa take opens with the dancers standing about 2 m apart and walking up to each other
# (the first 1-3 s) and most close with them stepping apart: not salsa, but 13 % of the frames, and
# a model trained on them makes couples that stand apart facing each other. Dancing, their roots
# stay within 1.2 m (the open position at arm's length included).
DANCE_REACH_M = 1.2


def dance_span(joints, reach=DANCE_REACH_M):
    """World joints (P >= 2, F, 25, 3), y up -> (start, stop): from the first to the last frame at
    which persons 1 and 2 stand within `reach` metres (horizontal root distance); the walk-in
    before and the walk-out after are left out, every frame between is kept."""
    roots = np.asarray(joints, np.float64)[:2, :, 0][..., [0, 2]]
    near = np.flatnonzero(np.linalg.norm(roots[0] - roots[1], axis=-1) <= reach)
    if len(near) == 0:
        raise ValueError(f"the partners never come within {reach} m of each other: nothing to keep")
    return int(near[0]), int(near[-1]) + 1


def build_cmu_2p(src, out):
    """Two persons: CMU salsa (subjects 60+61, one class) + the shake-hands take (18+19) as an extra."""
    src = Path(src)
    pairs = read_tsv(src / "cmu_salsa_pairs" / "pairs.tsv")
    jobs = [(r["pair_id"], 0, "test" if r["pair_id"] in CMU_TEST_SALSA else "train",
             [Path("cmu_salsa_pairs") / r["file_A"], Path("cmu_salsa_pairs") / r["file_B"]],
             f"CMU {r['cmu_trial_A']} + {r['cmu_trial_B']}: {r['description']}") for r in pairs]
    for r in read_tsv(src / "cmu_interaction_pairs" / "pairs.tsv"):
        jobs.append((f"{r['label']}_{r['pair_id']}", -1, "extra",
                     [Path("cmu_interaction_pairs") / "bvh" / f"{r['trial_A']}.bvh.gz",
                      Path("cmu_interaction_pairs") / "bvh" / f"{r['trial_B']}.bvh.gz"],
                     f"CMU {r['trial_A']} + {r['trial_B']}: {r['label']} (extra take, not a class)"))
    return build_from_bvh(
        out, "cmu-2p", 2, [("salsa", "salsa dance (couple)")], jobs, src, drop_first=True,  # frame 1 = T-pose
        trim=lambda name, label, joints: dance_span(joints) if label == 0 else None,
        trim_rule=f"each salsa take from the first to the last frame at which the partners' roots are within "
                  f"{DANCE_REACH_M} m of each other (horizontally): the walk-in before the dance and the "
                  f"walk-out after it are cut, every frame between is kept; the extra take is whole. "
                  f"takes: name -> [start, stop, frames before trimming] at 30 fps",
        split_rule="by take: salsa_13, salsa_14, salsa_15 -> test, the other 11 salsa takes -> train; "
                   "the shake-hands take (2.5 s, too short to learn and test a class) is kept as an "
                   "extra take with label -1 and split 'extra'",
        source_notes="CMU 60/61 salsa (cgspeed Daz BVH, cm) via papagina/Auto_Conditioned_RNN_motion@fbb7f64; "
                     "CMU 18_01/19_01 (cgspeed MotionBuilder BVH, 0.056444 m/unit) via "
                     "jeroenvanboxtel/BioMotionToolbox@55d5487. 120 fps -> 30 fps by taking every 4th frame "
                     "after dropping the T-pose frame 1.",
        licence="CMU Graphics Lab Motion Capture Database terms (mocap.cs.cmu.edu): free for all uses, "
                "including research and inclusion in commercial products; the data may not be resold "
                "directly, even in converted form; acknowledgement requested",
        attribution=CMU_ACK)

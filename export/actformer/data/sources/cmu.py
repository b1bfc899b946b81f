"""CMU two-person recipe: the salsa couples (subjects 60 + 61) and the shake-hands take."""
from pathlib import Path

from .common import build_from_bvh, read_tsv

CMU_ACK = ("The data used in this project was obtained from mocap.cs.cmu.edu. "
           "The database was created with funding from NSF EIA-0196217.")
CMU_TEST_SALSA = ("salsa_13", "salsa_14", "salsa_15")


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

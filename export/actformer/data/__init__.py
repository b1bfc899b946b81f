"""Real motion data: BVH reading, mapping to NTU-25, the processed dataset format and the feeder.

    from actformer.data import load_dataset, Feeder
    ds = load_dataset("datasets/cmu-2p.npz")
    x, y = Feeder(ds, "train", frames=60).sample_batch(32, 0)   # [32, P*3, 25, 60], [32]
"""
from .build import build
from .bvh import BVHError, forward_kinematics, parse_bvh, read_bvh
from .feeder import Feeder
from .format import Dataset, Take, load_dataset

__all__ = ["BVHError", "read_bvh", "parse_bvh", "forward_kinematics", "Dataset", "Take", "build",
           "load_dataset", "Feeder"]

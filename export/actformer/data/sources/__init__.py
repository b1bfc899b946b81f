"""Per-dataset recipes that build the dataset files of data/format.py: cmu, bandai (BVH, via
common.build_from_bvh) and ntu (Kinect .skeleton files)."""

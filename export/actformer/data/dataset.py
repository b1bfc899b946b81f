"""The dataset file and its builders, under their earlier module name: the format is
data/format.py, the recipes data/sources/, building by name data/build.py."""
from .build import BUILDERS, build  # noqa: F401
from .format import FPS, Dataset, Take, canonicalise_take, common_meta, file_sha256, load_dataset, write_dataset, write_npz  # noqa: F401
from .sources.bandai import BANDAI_ACK, build_bandai_1p  # noqa: F401
from .sources.cmu import CMU_ACK, build_cmu_2p  # noqa: F401
from .sources.common import build_from_bvh, build_takes, default_src  # noqa: F401

"""Building a dataset file by name: `python -m actformer.data build NAME` (data/sources/ recipes)."""
from pathlib import Path

from .sources.bandai import build_bandai_1p
from .sources.cmu import build_cmu_2p
from .sources.common import default_src
from .sources.ntu import build_ntu_dataset


def _ntu(persons):
    def build(src, out):
        build_ntu_dataset(src, out, persons)  # writes `out`; returns the spec dict
        return out
    return build


BUILDERS = {"cmu-2p": build_cmu_2p, "bandai-1p": build_bandai_1p, "ntu120-2p": _ntu(2), "ntu120-1p": _ntu(1)}


def build(name, src=None, out=None):
    if name not in BUILDERS:
        raise ValueError(f"unknown dataset {name!r}; choose from {', '.join(BUILDERS)}")
    src = Path(src) if src else default_src()
    out = Path(out) if out else Path("datasets") / f"{name}.npz"
    return BUILDERS[name](src, out)

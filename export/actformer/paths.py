"""Where the project's files are: the checkout the package runs from, found without assuming
how deep the package sits in it (an installed, non-editable package has no checkout around it)."""
import os
from pathlib import Path


def repo_root() -> Path:
    """ACTFORMER_ROOT when set; else the nearest folder, above this package or the working
    directory, that holds export/actformer (a checkout); else the working directory."""
    env = os.environ.get("ACTFORMER_ROOT")
    if env:
        return Path(env)
    for base in (Path(__file__).resolve().parent, Path.cwd().resolve()):
        for folder in (base, *base.parents):
            if (folder / "export" / "actformer").is_dir():
                return folder
    return Path.cwd()


def resolve_data_path(cfg, data_arg):
    """The dataset file of a run: the command line's as given, else the config's relative to the checkout."""
    path = Path(data_arg or cfg.data)
    if not data_arg and not path.is_absolute():
        path = repo_root() / path
    if not path.exists():
        raise FileNotFoundError(f"dataset {path} not found (config {cfg.name}: data={cfg.data!r}); "
                                f"build it with: python -m actformer.data build NAME --out {path}")
    return path

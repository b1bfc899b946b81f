"""python -m actformer.summary CONFIG [--frames T]: parameter counts as one JSON line."""
import argparse
import json

from .config import load_config
from .discriminator import Discriminator
from .generator import Generator


def count(module):
    return sum(p.numel() for p in module.parameters())


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("config")
    ap.add_argument("--frames", type=int, help="override model.frames (T)")
    args = ap.parse_args(argv)
    cfg = load_config(args.config)
    if args.frames:
        cfg.model.frames = args.frames
    g, d = Generator(cfg.model), Discriminator(cfg.model)
    print(json.dumps({"config": cfg.name, "generator_params": count(g), "discriminator_params": count(d),
                      "persons": cfg.model.persons, "frames": cfg.model.frames, "num_classes": cfg.model.num_classes,
                      "blocks": "".join(g.block_kinds)}))


if __name__ == "__main__":
    main()

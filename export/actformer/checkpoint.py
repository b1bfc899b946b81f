"""Checkpoint files: reading them, the generator they hold, compact snapshots, atomic writes.

Every module that reads a checkpoint comes here (export, sampling, snapshot, scripts), not to the
trainer. A checkpoint is a dict: format, config (to_dict), step, wall_time, G, D, G_ema, opt_g,
opt_d, rng, dataset identity, hardware, history, lineage (train.Trainer.state writes it).
"""
import copy
import os
from pathlib import Path

import torch

from .config import NETWORK_FIELDS, from_checkpoint_dict
from .generator import Generator


def lineage_entry(ckpt, source, src_model, **extra):
    """What a checkpoint made from another's weights (fine-tune, transfer, repair) records of it:
    the source, its step and its networks (config.NETWORK_FIELDS)."""
    return {"source": str(source), "step": int(ckpt["step"]), **extra,
            "networks": {k: getattr(src_model, k) for k in NETWORK_FIELDS}}


def effective_state(gen: Generator):
    """State of `gen` with spectral norm applied (W / sigma), keyed like a plain generator."""
    was_training = gen.training
    gen.eval()  # eval: read the stored singular vectors, no power iteration
    out = {}
    with torch.no_grad():
        for name, module in gen.named_modules():
            if hasattr(module, "parametrizations"):
                out[f"{name}.weight"] = module.weight.detach().clone()
        for name, tensor in gen.state_dict().items():
            if ".parametrizations." not in name:
                out[name] = tensor.detach().clone()
    gen.train(was_training)
    return out


def plain_generator(model_cfg):
    """A generator without spectral-norm parametrisations (EMA, export, inference)."""
    cfg = copy.deepcopy(model_cfg)
    cfg.spectral_norm_g = False
    return Generator(cfg)


def atomic_write(path, write):
    """Write a file so that readers see the old or the new one, never a half-written one:
    `write(tmp_path)` fills a temporary file beside it, which then replaces `path`."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def atomic_write_bytes(path, data: bytes):
    return atomic_write(path, lambda tmp: tmp.write_bytes(data))


def atomic_write_text(path, text: str):
    return atomic_write(path, lambda tmp: tmp.write_text(text))


def atomic_save(obj, path):
    """torch.save, atomically."""
    return atomic_write(path, lambda tmp: torch.save(obj, tmp))


def load_checkpoint(path):
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"checkpoint {path} does not exist")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as e:  # truncated or not a checkpoint
        raise ValueError(f"checkpoint {path} cannot be read: {e}") from None
    if not isinstance(ckpt, dict) or "G" not in ckpt or "config" not in ckpt:
        raise ValueError(f"checkpoint {path} is not an actformer checkpoint (no 'G'/'config')")
    return ckpt


def generator_from_checkpoint(ckpt, use_ema=True, where="checkpoint"):
    """(generator in eval mode, Config) from an already loaded checkpoint or snapshot."""
    cfg = from_checkpoint_dict(ckpt["config"], where=f"{where}: config")
    if use_ema and ckpt.get("G_ema") is not None:
        gen = plain_generator(cfg.model)
        gen.load_state_dict({k: v.float() for k, v in ckpt["G_ema"].items()})
    else:
        gen = Generator(cfg.model)
        gen.load_state_dict({k: v.float() if v.is_floating_point() else v for k, v in ckpt["G"].items()})
    return gen.eval(), cfg


def load_generator(path, use_ema=True):
    """(generator in eval mode, Config, checkpoint dict) from a checkpoint or snapshot file."""
    ckpt = load_checkpoint(path)
    gen, cfg = generator_from_checkpoint(ckpt, use_ema, where=str(path))
    return gen, cfg, ckpt


def snapshot(ckpt, with_moments=False):
    """Compact resumable snapshot: G, D, EMA weights in fp16, step, RNG state; with_moments adds
    Adam's running averages in compact form (compact_moments), so a resume continues the same
    optimisation instead of restarting Adam."""
    half = lambda sd: None if sd is None else {k: (v.half() if v.is_floating_point() else v) for k, v in sd.items()}
    out = {k: ckpt[k] for k in ("format", "config", "step", "wall_time", "rng", "dataset", "hardware", "history")}
    out["lineage"] = ckpt.get("lineage", [])
    out.update(format="actformer-snapshot-v1", G=half(ckpt["G"]), D=half(ckpt["D"]), G_ema=half(ckpt["G_ema"]))
    keep = with_moments and ckpt.get("opt_g") is not None
    out["opt_g"] = compact_moments(ckpt["opt_g"]) if keep else None
    out["opt_d"] = compact_moments(ckpt["opt_d"]) if keep else None
    return out


def compact_moments(opt_state):
    """Adam's state for a snapshot: exp_avg_sq in bf16 (fp32's range: squared gradients underflow
    fp16), exp_avg only where beta1 > 0 (with the paper's beta1 = 0 it is just the last gradient,
    which the next step recomputes). About the size of the fp16 weights, not 4x."""
    beta1 = {i: g["betas"][0] for g in opt_state["param_groups"] for i in g["params"]}
    state = {}
    for i, st in opt_state["state"].items():
        c = {"step": st["step"], "exp_avg_sq": st["exp_avg_sq"].to(torch.bfloat16)}
        if beta1.get(i, 0.0) != 0.0:
            c["exp_avg"] = st["exp_avg"].to(torch.bfloat16)
        state[i] = c
    return {"state": state, "param_groups": opt_state["param_groups"], "compact": True}


def expand_moments(opt_state):
    """The optimiser state_dict torch.optim.Adam loads, from a full or compact_moments one."""
    if not opt_state.get("compact"):
        return opt_state
    state = {}
    for i, st in opt_state["state"].items():
        sq = st["exp_avg_sq"].float()
        state[i] = {"step": st["step"], "exp_avg_sq": sq,
                    "exp_avg": st["exp_avg"].float() if "exp_avg" in st else torch.zeros_like(sq)}
    return {"state": state, "param_groups": opt_state["param_groups"]}

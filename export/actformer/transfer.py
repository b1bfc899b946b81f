"""Transfer from single-person to multi-person training: a multi-person generator starts from a
single-person model's weights (`train --config cmu_2p --transfer-from bandai-1p.pt`).

A P-person generator is the single-person one with an I-Former block (persons attend to each other
within a frame) before each T-Former block. So its T-Formers, input and output projections and
final norm take the single-person weights as they are; the I-Formers keep their fresh
initialisation (small weights on a residual path, so at the start each person moves as the source
model would). The positional embedding is copied to every person, with the target's own random
person embedding added to its person half, so the persons can tell each other apart. Classes of
the same name keep their embedding; a new class (salsa) starts from the mean of the source's. The
discriminator is not transferred: its input layer reads all persons at once, and it has to learn
the pair from the couples anyway.
"""
import torch

from .config import ConfigError, ModelConfig

# what must agree for the single-person weights to fit (and mean the same) in the new generator
GENERATOR_FORM = ("frames", "latent_size", "embed_dim", "depth", "num_heads", "mlp_ratio", "num_joints",
                  "out_normalize", "spectral_norm_g", "gp_scale")


def check_transferable(src: ModelConfig, dst: ModelConfig, source="checkpoint"):
    if src.persons != 1:
        raise ConfigError(f"--transfer-from {source}: a single-person model is needed, it has {src.persons} persons")
    if dst.persons < 2:
        raise ConfigError(f"--transfer-from {source}: the target config has {dst.persons} person; "
                          "use --finetune-from for a single-person model")
    differ = [f"{k} {getattr(src, k)} vs {getattr(dst, k)}" for k in GENERATOR_FORM if getattr(src, k) != getattr(dst, k)]
    if differ:
        raise ConfigError(f"--transfer-from {source}: its generator has another shape than the target config's: "
                          + ", ".join(differ))


def single_to_multi_person(src_state, src_classes, dst_state, dst_classes, person_init):
    """A state dict for the multi-person generator: `dst_state` (its fresh initialisation, keyed like
    the target module, spectral-norm parametrised or plain) with every weight the single-person
    `src_state` has a place for. `person_init` [1, P, D/2]: the target's random person embedding."""
    out = dict(dst_state)
    for key, value in src_state.items():
        if key.startswith("blocks."):  # T-Former i of the source is block 2i + 1 of the (I, T) pairs
            _, i, rest = key.split(".", 2)
            key = f"blocks.{2 * int(i) + 1}.{rest}"
        if key in ("pos_embed", "class_embed.weight"):
            continue
        if key not in out or out[key].shape != value.shape:
            raise ConfigError(f"--transfer-from: the source's {key} {tuple(value.shape)} has no place in the target generator")
        out[key] = value.to(out[key].dtype).clone()
    pos = src_state["pos_embed"].float()                            # [T+1, 1, D], all of it learnt per frame
    half = pos.shape[-1] // 2
    persons = person_init.shape[1]
    apart = torch.cat([torch.zeros(1, persons, half), person_init.float()], -1)  # persons told apart
    out["pos_embed"] = (pos.expand(-1, persons, -1) + apart).to(dst_state["pos_embed"].dtype)
    src_cls = src_state["class_embed.weight"]
    index = {name: i for i, name in enumerate(src_classes)}
    out["class_embed.weight"] = torch.stack([src_cls[index[n]] if n in index else src_cls.mean(0)
                                             for n in dst_classes]).to(dst_state["class_embed.weight"].dtype)
    return out

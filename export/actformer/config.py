"""Config dataclasses and YAML loading. Unknown keys and bad values fail loudly, naming the key."""
import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import yaml

CONFIG_DIR = Path(__file__).parent / "configs"


class ConfigError(ValueError):
    pass


@dataclass
class ModelConfig:
    persons: int = 2            # P
    frames: int = 60            # T: generated frames (= latent steps)
    num_classes: int = 26
    latent_size: int = 120      # Z
    embed_dim: int = 200
    depth: int = 2              # pairs of (I-Former, T-Former) blocks
    num_heads: int = 8
    mlp_ratio: float = 2.0
    out_normalize: str = "skeleton"   # skeleton (unit limbs, the canonical form) | none (raw head output)
    spectral_norm_g: bool = True
    spectral_norm_d: bool = True
    gp_scale: float = 100.0     # s_c = gp_scale * (c + 1) / Z
    num_joints: int = 25
    # How the networks are built and initialised. The defaults are the official ActFormer code's
    # (Szy-Young/ActFormer); LEGACY_NETWORKS lists this project's first choices, kept as options.
    d_spectral_norm: str = "layer"  # layer: one sigma per graph-conv layer, all joints stacked | joint: one per joint
    d_flow: str = "backward"        # backward: x[t] - x[t-1], zero first frame | forward: x[t+1] - x[t], zero last
    d_final_pad: int = 1            # time padding of the final conv (1: 3 windows at T = 60, the last frames covered)
    g_final_norm_sn: bool = True    # spectral norm on the generator's final LayerNorm (gain scaled to unit norm)
    init: str = "paper"             # paper: N(0, 0.02) weights, zero biases, LN gain N(1, 0.02) | torch: PyTorch defaults
    # Beyond the paper (issue 13, off by default): the discriminator also reads, at every joint,
    # each person's root offset to the partner (the mean of the others' roots), and its flow, so
    # where the partners stand is as visible to it as a joint's own motion. Needs persons >= 2.
    d_pair_features: bool = False


# The networks as this project first built them (before issue 11). Checkpoints written before
# these keys existed carry none of them and were trained with these values.
LEGACY_NETWORKS = {"d_spectral_norm": "joint", "d_flow": "forward", "d_final_pad": 0,
                   "g_final_norm_sn": False, "init": "torch"}
# What a model's metadata and lineage record of its networks: issue 11's five fields, and whether
# the discriminator read the partner offsets (issue 13; absent in files written before it: off).
NETWORK_FIELDS = (*LEGACY_NETWORKS, "d_pair_features")
# The keys that shape only the discriminator: a fine-tune may change them (D re-adapts), while the
# generator's must stay as its weights were trained.
DISCRIMINATOR_KEYS = ("d_spectral_norm", "d_flow", "d_final_pad")


# Train keys that older checkpoints carry and nothing reads any more.
REMOVED_TRAIN_KEYS = ("log_every",)


@dataclass
class TrainConfig:
    batch_size: int = 64
    lr_g: float = 2e-4
    lr_d: float = 2e-4
    betas: tuple = (0.0, 0.999)
    d_steps: int = 4            # discriminator steps per generator step
    epochs: int = 500
    ema: float = 0.999          # 0 disables the EMA generator
    bf16: bool = False
    class_balanced: bool = False
    # Differentiable augmentation of everything the discriminator sees (real and fake alike), each
    # transform applied to a sample with this probability: a yaw turn of up to 30 degrees and a
    # ground shift of up to 0.5 m. 0 = the paper's training. Against D overfitting on small data.
    augment: float = 0.0
    # Augmentation of the real takes themselves (what the generator learns to make; data/feeder.py):
    # a left-right mirror image of the whole scene with this probability, a turn of the whole scene
    # about the vertical by up to scene_rotate degrees, playback speed changed by up to scene_speed
    # (0.15: 0.85x to 1.15x). All 0 = the takes as recorded (the paper).
    scene_mirror: float = 0.0
    scene_rotate: float = 0.0
    scene_speed: float = 0.0
    # R1 gradient penalty on real windows (gamma/2 E|grad_x D(x)|^2, Mescheder et al. 2018),
    # applied lazily once per cycle. 0 = the paper's training. Against D oscillation on small data.
    r1: float = 0.0
    # The discriminator reads [clip, clip played backwards] (train.time_reflect), so that the clip's
    # last frames, which it otherwise weighs ~20x less than the middle, are judged too. Off = the paper.
    d_time_reflect: bool = False
    # Mode seeking (MSGAN, Mao et al. 2019): the generator step pairs its batch halves on the same
    # labels and adds mode_seeking * 1 / (|G(z1) - G(z2)| / |z1 - z2|), so that latents far apart
    # may not give near-identical clips. 0 = the paper's training. Against low diversity on small data.
    mode_seeking: float = 0.0
    # Negative pairs (beyond the paper, issue 13; negative data augmentation, Sinha et al. 2021): each
    # discriminator step is also shown half a batch of real windows with the partners pushed further
    # apart (uniformly negative_push_min..max metres, 0.4-1.5 by default), as fake, with this weight on
    # their hinge term. A trained D otherwise rates real couples pushed apart as more real
    # (scripts/diagnostics/probe_discriminator.py), so nothing pulls the generated partners together. 0 = off (the paper). Needs model.persons >= 2.
    negative_pairs: float = 0.0
    # A smaller push makes harder negatives: a D that calls 0.4 m extra fake may still pass a generated
    # couple 0.25 m too far apart (issue 13: 0.92 m against the real 0.68).
    negative_push_min: float = 0.4
    negative_push_max: float = 1.5
    # Partner-distance matching (beyond the paper, issue 13): the generator also pays distance_match x
    # the 1-D Wasserstein distance between its batch's per-clip partner distances and a real batch's
    # (mean horizontal root distance over the window, as metrics.partner_distance). A trained D's
    # gradient on generated couples points apart (docs/status.md, twentieth session), so the GAN
    # loss alone lets them drift. 0 = off (the paper). Needs model.persons >= 2.
    distance_match: float = 0.0
    # Partner-facing matching (beyond the paper, issue 13): the same for how squarely the partners
    # face each other (metrics.partner_facing, per clip): the couples face each other more squarely
    # than the real ones (0.87 against 0.71 training, 0.58 held-out), who turn. 0 = off (the paper).
    facing_match: float = 0.0
    checkpoint_every: int = 200  # cycles
    # Also keep the checkpoint of every keep_every-th cycle as step-N.pt beside last.pt (a multiple of
    # checkpoint_every; 0 = last.pt only), so a run's steps can be evaluated and chosen among afterwards.
    keep_every: int = 0
    seed: int = 0
    threads: int = 0            # 0 = torch default


@dataclass
class Config:
    name: str = "custom"
    data: str = ""              # dataset file, relative to the repository root
    model: ModelConfig = field(default_factory=ModelConfig)
    train: TrainConfig = field(default_factory=TrainConfig)


def _fill(cls, values, where):
    if values is None:
        return cls()
    if not isinstance(values, dict):
        raise ConfigError(f"{where}: expected a mapping, got {type(values).__name__}")
    known = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - set(known))
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {unknown}; known: {sorted(known)}")
    out = cls()
    for key, value in values.items():
        default = getattr(out, key)
        if isinstance(default, bool):
            if not isinstance(value, bool):
                raise ConfigError(f"{where}.{key}: expected true/false, got {value!r}")
        elif isinstance(default, (int, float)) and not isinstance(default, bool):
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ConfigError(f"{where}.{key}: expected a number, got {value!r}")
            value = type(default)(value) if isinstance(default, float) or float(value).is_integer() else value
            if isinstance(default, int) and not float(value).is_integer():
                raise ConfigError(f"{where}.{key}: expected an integer, got {value!r}")
        elif isinstance(default, tuple):
            value = tuple(float(v) for v in value)
        setattr(out, key, value)
    return out


def validate(cfg: Config):
    m, t = cfg.model, cfg.train
    checks = [
        (m.persons >= 1, "model.persons must be >= 1"),
        (m.frames >= 8, "model.frames must be >= 8"),
        (m.num_classes >= 1, "model.num_classes must be >= 1"),
        (m.latent_size >= 1, "model.latent_size must be >= 1"),
        (m.embed_dim % m.num_heads == 0, f"model.embed_dim ({m.embed_dim}) must be divisible by model.num_heads ({m.num_heads})"),
        (m.embed_dim % 2 == 0, "model.embed_dim must be even (half temporal, half per-person positional channels)"),
        (m.depth >= 1, "model.depth must be >= 1"),
        (m.out_normalize in ("skeleton", "none"), f"model.out_normalize must be skeleton|none, got {m.out_normalize!r}"),
        (m.num_joints == 25, "model.num_joints must be 25 (the canonical NTU-25 skeleton)"),
        (m.d_spectral_norm in ("layer", "joint"), f"model.d_spectral_norm must be layer|joint, got {m.d_spectral_norm!r}"),
        (m.d_flow in ("backward", "forward"), f"model.d_flow must be backward|forward, got {m.d_flow!r}"),
        (m.d_final_pad in (0, 1), f"model.d_final_pad must be 0 or 1, got {m.d_final_pad!r}"),
        (m.init in ("paper", "torch"), f"model.init must be paper|torch, got {m.init!r}"),
        (not m.d_pair_features or m.persons >= 2, "model.d_pair_features needs model.persons >= 2 (a partner to relate to)"),
        (t.batch_size >= 1, "train.batch_size must be >= 1"),
        (t.lr_g > 0 and t.lr_d > 0, "train.lr_g and train.lr_d must be > 0"),
        (len(t.betas) == 2 and all(0 <= b < 1 for b in t.betas), "train.betas must be two floats in [0, 1)"),
        (t.d_steps >= 1, "train.d_steps must be >= 1"),
        (0 <= t.ema < 1, "train.ema must be in [0, 1)"),
        (0 <= t.augment < 1, "train.augment must be a probability in [0, 1) (0 = off)"),
        (0 <= t.scene_mirror <= 1, "train.scene_mirror must be a probability in [0, 1]"),
        (0 <= t.scene_rotate <= 180, "train.scene_rotate must be in [0, 180] degrees"),
        (0 <= t.scene_speed < 0.5, "train.scene_speed must be a fraction in [0, 0.5)"),
        (t.r1 >= 0, "train.r1 must be >= 0 (0 = off)"),
        (t.mode_seeking >= 0, "train.mode_seeking must be >= 0 (0 = off)"),
        (t.negative_pairs >= 0, "train.negative_pairs must be >= 0 (0 = off)"),
        (t.negative_pairs == 0 or m.persons >= 2, "train.negative_pairs needs model.persons >= 2 (partners to push apart)"),
        (t.distance_match >= 0, "train.distance_match must be >= 0 (0 = off)"),
        (t.distance_match == 0 or m.persons >= 2, "train.distance_match needs model.persons >= 2 (partners to measure)"),
        (t.facing_match >= 0, "train.facing_match must be >= 0 (0 = off)"),
        (t.facing_match == 0 or m.persons >= 2, "train.facing_match needs model.persons >= 2 (partners to measure)"),
        (0 < t.negative_push_min <= t.negative_push_max,
         f"train.negative_push_min..max must satisfy 0 < min <= max metres, got "
         f"{t.negative_push_min}..{t.negative_push_max}"),
        (t.mode_seeking == 0 or t.batch_size % 2 == 0,
         f"train.mode_seeking pairs the batch's halves: train.batch_size must be even, got {t.batch_size}"),
        (t.checkpoint_every >= 1, "train.checkpoint_every must be >= 1"),
        (t.keep_every >= 0 and t.keep_every % t.checkpoint_every == 0,
         f"train.keep_every must be 0 (off) or a multiple of train.checkpoint_every ({t.checkpoint_every}), got {t.keep_every}"),
    ]
    for ok, msg in checks:
        if not ok:
            raise ConfigError(msg)
    return cfg


def from_dict(values, where="config"):
    if not isinstance(values, dict):
        raise ConfigError(f"{where}: top level must be a mapping")
    unknown = sorted(set(values) - {"name", "data", "model", "train"})
    if unknown:
        raise ConfigError(f"{where}: unknown top-level key(s) {unknown}")
    cfg = Config(
        name=str(values.get("name", "custom")),
        data=str(values.get("data", "") or ""),
        model=_fill(ModelConfig, values.get("model"), f"{where}: model"),
        train=_fill(TrainConfig, values.get("train"), f"{where}: train"),
    )
    return validate(cfg)


def from_checkpoint_dict(values, where="checkpoint: config"):
    """A config stored in a checkpoint. Keys that did not exist when it was written take the values
    the checkpoint was trained with (LEGACY_NETWORKS), not today's defaults."""
    if isinstance(values, dict) and isinstance(values.get("model"), dict):
        values = {**values, "model": {**LEGACY_NETWORKS, **values["model"]}}
    if isinstance(values, dict) and isinstance(values.get("train"), dict):  # keys removed since, never read
        values = {**values, "train": {k: v for k, v in values["train"].items() if k not in REMOVED_TRAIN_KEYS}}
    return from_dict(values, where=where)


def legacy_networks(model: ModelConfig):
    """Switch a model config's networks to LEGACY_NETWORKS (before training: the weights differ)."""
    for key, value in LEGACY_NETWORKS.items():
        setattr(model, key, value)
    return model


def discriminator_networks(model: ModelConfig, networks: str):
    """Set only the discriminator's keys to `networks` ("paper": the official code's, "legacy")."""
    source = LEGACY_NETWORKS if networks == "legacy" else {k: getattr(ModelConfig(), k) for k in DISCRIMINATOR_KEYS}
    for key in DISCRIMINATOR_KEYS:
        setattr(model, key, source[key])
    return model


def use_legacy_networks(cfg: Config):
    legacy_networks(cfg.model)
    return validate(cfg)


def load_config(name_or_path):
    """A packaged config name (e.g. 'ntu120_2p') or a YAML file path."""
    path = Path(name_or_path)
    if not path.exists():
        candidate = CONFIG_DIR / f"{name_or_path}.yaml"
        if not candidate.exists():
            names = sorted(p.stem for p in CONFIG_DIR.glob("*.yaml"))
            raise ConfigError(f"config {name_or_path!r}: no such file, and not a packaged config {names}")
        path = candidate
    try:
        values = yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        raise ConfigError(f"{path}: invalid YAML: {e}") from None
    return from_dict(values, where=str(path))


def to_dict(cfg: Config):
    d = dataclasses.asdict(cfg)
    d["train"]["betas"] = list(d["train"]["betas"])
    return d

# One person, the 16 Bandai-Namco dataset-1 contents (CC BY-NC 4.0).
# Networks: the official code's (ModelConfig defaults); `train --networks legacy` for this project's first.
name: bandai-1p
data: datasets/bandai-1p.npz
model: {persons: 1, frames: 60, num_classes: 16, latent_size: 120, embed_dim: 200, depth: 2}
train: {batch_size: 64, lr_g: 2.0e-4, lr_d: 2.0e-4, betas: [0.0, 0.999], d_steps: 4, epochs: 500, ema: 0.995, bf16: true, checkpoint_every: 25}

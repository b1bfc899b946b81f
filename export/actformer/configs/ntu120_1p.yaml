# Single-person NTU RGB+D 120 (the 94 one-person classes); no I-Former blocks.
# Networks: the official code's (ModelConfig defaults); `train --networks legacy` for this project's first.
name: ntu120_1p
data: datasets/ntu120-1p.npz
model: {persons: 1, frames: 60, num_classes: 94, latent_size: 120, embed_dim: 200, depth: 2}
train: {batch_size: 64, lr_g: 2.0e-4, lr_d: 2.0e-4, betas: [0.0, 0.999], d_steps: 4, epochs: 500}

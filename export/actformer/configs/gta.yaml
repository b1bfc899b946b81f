# GTA-Combat-style multi-person setting: P persons (2..5), one class. Set persons to your data.
# Networks: the official code's (ModelConfig defaults); `train --networks legacy` for this project's first.
name: gta
data: datasets/gta.npz
model: {persons: 5, frames: 60, num_classes: 1, latent_size: 120, embed_dim: 200, depth: 2}
train: {batch_size: 64, lr_g: 2.0e-4, lr_d: 2.0e-4, betas: [0.0, 0.999], d_steps: 4, epochs: 500}

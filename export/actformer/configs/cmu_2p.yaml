# Two persons, CMU interaction takes (salsa). Built from ../shared/data by actformer.data.
# Networks: the official code's (ModelConfig defaults); `train --networks legacy` for this project's first.
name: cmu-2p
data: datasets/cmu-2p.npz
model: {persons: 2, frames: 60, num_classes: 1, latent_size: 120, embed_dim: 200, depth: 2}
train: {batch_size: 64, lr_g: 2.0e-4, lr_d: 2.0e-4, betas: [0.0, 0.999], d_steps: 4, epochs: 500, ema: 0.995, bf16: true, checkpoint_every: 25}

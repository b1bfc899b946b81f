# The paper's NTU-2P setting (Table 1): 26 two-person classes of NTU RGB+D 120.
# Networks: the official code's (ModelConfig defaults); `train --networks legacy` for this project's first.
name: ntu120_2p
data: datasets/ntu120-2p.npz   # build with: python -m actformer.data build ntu120-2p --src YOUR_NTU_DIR
model: {persons: 2, frames: 60, num_classes: 26, latent_size: 120, embed_dim: 200, depth: 2}
train: {batch_size: 64, lr_g: 2.0e-4, lr_d: 2.0e-4, betas: [0.0, 0.999], d_steps: 4, epochs: 500}

"""ActFormer: a Transformer-generator GAN for action-conditioned multi-person 3D motion."""
__version__ = "0.1.0"

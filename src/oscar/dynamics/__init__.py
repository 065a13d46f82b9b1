"""Learned dynamics: DeLaN base, bounded residual, latent extrinsics, learner (paper III)."""

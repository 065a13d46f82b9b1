"""Learned dynamics: DeLaN base, bounded residual, latent extrinsics, learner (paper III).

`sample.DynamicsSample` is what the env records and the learner trains on; `fit` fits a model
to a dataset offline, `learner.DynamicsLearner` steps it online (one step per PPO minibatch).
"""

from oscar.dynamics.fit import FitConfig, FitResult, fit
from oscar.dynamics.model import DynamicsModel, DynamicsModelConfig
from oscar.dynamics.sample import DynamicsSample

__all__ = [
    "DynamicsModel",
    "DynamicsModelConfig",
    "DynamicsSample",
    "FitConfig",
    "FitResult",
    "fit",
]

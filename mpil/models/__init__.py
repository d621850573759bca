"""Networks for imitation learning: encoders, set aggregators, Gaussian decoders, MP heads, models (Fig. 3.4)."""

from mpil.models.aggregation import BayesianAggregator, MeanAggregator
from mpil.models.decoders import GaussianDecoder, ParamGaussian
from mpil.models.encoders import ImageEncoder, VectorEncoder
from mpil.models.heads import MPHead, MPSpec, make_prodmp
from mpil.models.models import CNMP, MPModel, StepBC, TrajectoryModel
from mpil.models.nets import LatentGaussian, tril_from_vector

__all__ = [
    "BayesianAggregator", "CNMP", "GaussianDecoder", "ImageEncoder", "LatentGaussian",
    "MPHead", "MPModel", "MPSpec", "MeanAggregator", "ParamGaussian", "StepBC", "TrajectoryModel", "VectorEncoder",
    "make_prodmp", "tril_from_vector",
]

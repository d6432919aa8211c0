"""Gaussian belief pytree shared by every Gaussian filter."""

from typing import NamedTuple

import jax


class GaussianBelief(NamedTuple):
    """A Gaussian belief N(mean, cov).

    Attributes:
      mean: [n] mean (for error-state filters: the nominal state, which may be larger
        than the covariance dimension, e.g. a quaternion state with a 3-D attitude error).
      cov: [N, N] covariance of the (error) state.
    """

    mean: jax.Array
    cov: jax.Array

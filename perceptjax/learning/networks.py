"""Flax networks shared by the learners (MDGPS global policies; GAIL and skill-embedding
policies, discriminators and inference networks build on the same MLP)."""

from collections.abc import Sequence

import flax.linen as nn

__all__ = ["MLP"]


class MLP(nn.Module):
    """ReLU MLP ``[..., i] -> [..., out]`` with a linear output layer.

    Attributes:
      hidden: widths of the hidden layers (the dissertation's reacher: 2×32, door: 2×100).
      out: output size.
      zero_output: initialise the output layer's kernel at zero (a policy that starts at a
        zero mean, as MDGPS's does).
    """

    hidden: Sequence[int]
    out: int
    zero_output: bool = True

    @nn.compact
    def __call__(self, o):
        h = o
        for width in self.hidden:
            h = nn.relu(nn.Dense(width)(h))
        init = nn.initializers.zeros if self.zero_output else nn.initializers.lecun_normal()
        return nn.Dense(self.out, kernel_init=init)(h)

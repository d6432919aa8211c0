"""Flax networks shared by the learners (MDGPS global policies; GAIL and skill-embedding
policies, discriminators and inference networks build on the same MLP)."""

from collections.abc import Callable, Sequence

import flax.linen as nn

__all__ = ["MLP"]


class MLP(nn.Module):
    """MLP ``[..., i] -> [..., out]`` (ReLU unless ``activation`` says otherwise) with a
    linear output layer.

    Attributes:
      hidden: widths of the hidden layers (the dissertation's reacher: 2×32, door: 2×100).
      out: output size.
      zero_output: initialise the output layer's kernel at zero (a policy that starts at a
        zero mean, as MDGPS's does).
      activation: the hidden layers' nonlinearity (the skill-embedding networks: ELU).
    """

    hidden: Sequence[int]
    out: int
    zero_output: bool = True
    activation: Callable = nn.relu

    @nn.compact
    def __call__(self, o):
        h = o
        for width in self.hidden:
            h = self.activation(nn.Dense(width)(h))
        init = nn.initializers.zeros if self.zero_output else nn.initializers.lecun_normal()
        return nn.Dense(self.out, kernel_init=init)(h)

"""perceptjax: closed perception-action loops in JAX.

Subpackages: ``core``, ``observability``, ``trajectory``, ``estimation``, ``systems``,
``planning``, ``io``.
"""

__version__ = "0.1.0"

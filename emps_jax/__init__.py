"""emps-jax: Explicit MPS (E-MPS) particles in JAX for tsunami loads on bridges."""

__version__ = "0.1.0"

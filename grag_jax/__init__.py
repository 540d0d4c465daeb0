"""grag_jax: JAX-native hand-object tracking with Sum-of-Gaussians (GraG Stage 3)."""

__version__ = "0.1.0"

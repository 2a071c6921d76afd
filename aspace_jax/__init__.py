"""aspace_jax: action-specific motion priors for Bayesian 3D human body tracking in JAX."""

__version__ = "0.1.0"

"""mpsjax: a differentiable Moving Particle Semi-implicit (MPS) solver in JAX for sloshing tanks."""
import jax as _jax

_jax.config.update("jax_enable_x64", True)  # float64 available; each run picks its precision explicitly

__version__ = "0.1.0"

import jax

# Tests compare numbers in float64.
jax.config.update("jax_enable_x64", True)

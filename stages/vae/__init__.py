"""train-vae: motion VAEs over the relative trajectory representation (thesis 3.2).

``autoregressive`` (3.2.2): conditional VAE, one 16-d latent per 20 steps given a 2-step context.
``spline`` (3.2.3): latent trajectories as cubic B-splines with two polar dimensions.
The planner uses both only through :mod:`stages.vae.api`.
"""

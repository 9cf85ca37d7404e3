"""Frame encoders and their latents: the VAE core, the behaviour and frame encoders, top-k order.

Below both ``hsr_curate.scale`` (whose shard jobs run the encoders) and ``hsr_curate.retrieve``
(whose methods train them and rank their latents), so neither has to import the other's internals.
Depends only on the base utilities (config, errors, console, cache).
"""

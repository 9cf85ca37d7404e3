"""CLI verbs: each module defines ``register(app)`` and keeps to argument parsing and output."""

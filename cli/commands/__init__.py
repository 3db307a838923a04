"""The command groups of the dhkit CLI; each module has ``register(app)``."""

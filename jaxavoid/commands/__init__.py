"""Sub-commands of the ``jaxavoid`` CLI, one module each with ``register(subparsers)``."""

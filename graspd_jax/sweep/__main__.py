"""``python -m graspd_jax.sweep``."""

import sys

from graspd_jax.sweep.cli import main

if __name__ == "__main__":
    sys.exit(main())

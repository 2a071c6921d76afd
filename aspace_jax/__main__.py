import sys

from aspace_jax.cli import main

sys.exit(main())

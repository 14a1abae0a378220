"""``python -m spherical_joint_sim`` is the ``spherical-joint-sim`` command."""
import sys

from .cli import main

sys.exit(main())

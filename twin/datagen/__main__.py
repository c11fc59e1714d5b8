"""``python -m twin.datagen``: generate grasp data in the Jacquard layout (see twin.datagen.cli)."""
import sys

from twin.datagen.cli import main

sys.exit(main())

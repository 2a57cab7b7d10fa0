import sys

from jose_gym.cli import main

sys.exit(main())

import sys

from irlbench.cli import main

sys.exit(main())

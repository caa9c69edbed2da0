import sys

from snake_energy.launch.cli import main

sys.exit(main())

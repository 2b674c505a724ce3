import sys

from gmmloco_cli.app import main

sys.exit(main())

"""`python -m gcs.cli ...` is `swarm-gcs ...`."""

import sys

from gcs.cli.main import main

sys.exit(main())

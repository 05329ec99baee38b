import sys

from s2r.cli import main

sys.exit(main())

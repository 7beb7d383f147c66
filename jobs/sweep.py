"""`python -m jobs.sweep`: the entry point; the work is in jobs.run.sweep."""

import sys

from jobs.run.sweep import main

if __name__ == "__main__":
    sys.exit(main())

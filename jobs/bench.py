"""`python -m jobs.bench`: the entry point; the work is in jobs.ops.bench."""

import sys

from jobs.ops.bench import main

if __name__ == "__main__":
    sys.exit(main())

"""`python -m jobs.nightly`: the entry point; the work is in jobs.ops.nightly."""

import sys

from jobs.ops.nightly import main

if __name__ == "__main__":
    sys.exit(main())

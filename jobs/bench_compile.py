"""`python -m jobs.bench_compile`: the entry point; the work is in jobs.ops.bench_compile."""

import sys

from jobs.ops.bench_compile import main

if __name__ == "__main__":
    sys.exit(main())

"""Exit 0 if a URL answers 2xx within 4 s, else 1: the compose healthchecks (no curl in slim)."""

import sys
import urllib.request

try:
    with urllib.request.urlopen(sys.argv[1], timeout=4) as response:
        sys.exit(0 if 200 <= response.status < 300 else 1)
except Exception as error:  # any failure is "unhealthy"; say why in `docker inspect`
    print(f"{sys.argv[1]}: {error}", file=sys.stderr)
    sys.exit(1)

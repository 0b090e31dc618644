"""HTTP edge: response headers (headers.py) and request size limits (limits.py)."""

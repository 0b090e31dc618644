"""The platform's I/O shell: sessions at 30 Hz, the store, the REST API and the CLI.

Nothing here runs at import time; build an app with :func:`server.app.create_app`.
"""

"""A participant's live session: the sans-I/O protocol (protocol.py), its asyncio adapter
(adapter.py), the outgoing frames (frames.py), the endpoint (endpoint.py), the live registry
(registry.py), the wire messages (messages.py) and uvicorn's socket with its fast paths
(socket_protocol.py). Reference: docs/protocol.md, docs/architecture.md.
"""
